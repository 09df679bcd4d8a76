# mudcrack service image: `docker-compose up` (see docker-compose.yml and the README).
# Build stage: the release binary of the workspace.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY engine engine
COPY store store
COPY design design
COPY queue queue
# The calibration plot's charts, a dependency of the service.
COPY charts charts
COPY server server
COPY study study
COPY cli cli
# The studies' prose, compiled into `mudcrack report`.
COPY examples/studies examples/studies
COPY migrations migrations
RUN cargo build --release --locked -p mudcrack \
    && cp target/release/mudcrack /usr/local/bin/mudcrack

# Runtime stage: the binary, the dashboard's static files, an unprivileged user, /data.
FROM debian:bookworm-slim
RUN useradd --system --create-home --home-dir /home/mudcrack mudcrack \
    && mkdir /data && chown mudcrack:mudcrack /data
COPY --from=build /usr/local/bin/mudcrack /usr/local/bin/mudcrack
# Found by default next to the binary (share/mudcrack/web); --web makes it explicit.
COPY web /usr/local/share/mudcrack/web
USER mudcrack
VOLUME /data
EXPOSE 8080
# Bound off loopback, the server refuses to start without MUDCRACK_TOKEN (from the
# environment), and every POST then needs `Authorization: Bearer $MUDCRACK_TOKEN`.
ENTRYPOINT ["mudcrack"]
CMD ["serve", "--data", "/data", "--bind", "0.0.0.0:8080", "--web", "/usr/local/share/mudcrack/web"]
