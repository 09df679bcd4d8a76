# The mudcrack service: `MUDCRACK_TOKEN=... docker-compose up --build`, then
# http://localhost:8080/ (dashboard) and http://localhost:8080/api/ (API).
# Version 3 schema without newer keys, so Debian's docker-compose 1.29 reads it too.
version: "3.8"

services:
  mudcrack:
    build:
      context: .
      dockerfile: Dockerfile
    image: mudcrack:latest
    environment:
      # Passed through from the shell: required, since the container binds 0.0.0.0.
      - MUDCRACK_TOKEN
      - RUST_LOG=info,sqlx=warn
    # Worker threads default to the container's cores; override e.g. with
    # command: ["serve", "--data", "/data", "--bind", "0.0.0.0:8080", "--workers", "4"]
    ports:
      - "8080:8080"
    volumes:
      - mudcrack-data:/data
    # SIGTERM hands running cases back to the queue; give them time to stop.
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  mudcrack-data:
