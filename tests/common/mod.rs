//! Helpers shared by the end-to-end tests: a fresh data directory, a service on a loopback
//! port, plain HTTP/1.1 requests and a server-sent-events reader, over real sockets.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mudcrack::serve::ServeConfig;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

pub const TINY_BASE: &str =
    r#"{"sample.length_mm": 6, "sample.height_mm": 3, "drying.w_final_pct": 25}"#;

pub fn tiny_base() -> Value {
    serde_json::from_str(TINY_BASE).unwrap()
}

/// A fresh, empty directory under cargo's per-target scratch directory.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mudcrack-service")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Starts `mudcrack` as `cmd` describes (a `serve` on port 0, stdout left to this function)
/// and returns it with the address from its first line, `listening on ADDR`.
pub fn start_binary(mut cmd: std::process::Command) -> (std::process::Child, SocketAddr) {
    use std::io::BufRead;
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("the mudcrack binary starts");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .parse()
        .unwrap();
    (child, addr)
}

pub fn config(dir: &Path, workers: usize) -> ServeConfig {
    let mut cfg = ServeConfig::new(dir.to_path_buf());
    cfg.bind = "127.0.0.1:0".parse().unwrap();
    cfg.workers = workers;
    cfg.lease_secs = 5.0;
    cfg.poll = Duration::from_millis(50);
    cfg
}

/// One HTTP/1.1 request over a fresh connection; returns status and body.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&[u8]>,
    headers: &[(&str, &str)],
) -> (u16, Vec<u8>) {
    let (status, _, body) = request(addr, method, path, body, headers).await;
    (status, body)
}

/// One HTTP/1.1 request over a fresh connection; returns status, the response head
/// (lower-cased) and the body.
pub async fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&[u8]>,
    headers: &[(&str, &str)],
) -> (u16, String, Vec<u8>) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let body = body.unwrap_or(b"");
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    // The server may answer (413) before reading the whole body.
    let _ = s.write_all(body).await;
    let mut buf = Vec::new();
    let _ = s.read_to_end(&mut buf).await;
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a complete HTTP response");
    let head = String::from_utf8_lossy(&buf[..split]).to_lowercase();
    let status: u16 = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    let mut rest = buf[split + 4..].to_vec();
    if head.contains("transfer-encoding: chunked") {
        let mut out = Vec::new();
        loop {
            let eol = rest.windows(2).position(|w| w == b"\r\n").unwrap();
            let n = usize::from_str_radix(std::str::from_utf8(&rest[..eol]).unwrap().trim(), 16)
                .unwrap();
            if n == 0 {
                break;
            }
            out.extend_from_slice(&rest[eol + 2..eol + 2 + n]);
            rest = rest[eol + 2 + n + 2..].to_vec();
        }
        rest = out;
    }
    (status, head, rest)
}

pub async fn get_json(addr: SocketAddr, path: &str) -> (u16, Value) {
    let (st, body) = http(addr, "GET", path, None, &[]).await;
    (st, serde_json::from_slice(&body).unwrap_or(Value::Null))
}

pub async fn post_json(addr: SocketAddr, path: &str, body: &[u8]) -> (u16, Value) {
    let (st, body) = http(addr, "POST", path, Some(body), &[]).await;
    (st, serde_json::from_slice(&body).unwrap_or(Value::Null))
}

pub async fn submit(addr: SocketAddr, spec: Value) -> i64 {
    let (st, v) = post_json(addr, "/api/sweeps", spec.to_string().as_bytes()).await;
    assert_eq!(st, 201, "{v}");
    v["id"].as_i64().unwrap()
}

/// Polls a sweep until no case is queued or running.
pub async fn wait_finished(addr: SocketAddr, id: i64, limit: Duration) -> Value {
    let t0 = Instant::now();
    loop {
        let (st, v) = get_json(addr, &format!("/api/sweeps/{id}")).await;
        assert_eq!(st, 200, "{v}");
        if v["finished"] == json!(true) {
            return v;
        }
        assert!(t0.elapsed() < limit, "sweep {id} did not finish: {v}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A subscriber of `/api/events` over a raw socket: decodes the chunked body and splits it
/// into server-sent events.
pub struct Sse {
    stream: tokio::net::TcpStream,
    /// Undecoded bytes of the chunked body.
    raw: Vec<u8>,
    /// Decoded text not yet split into events.
    text: String,
    pub head: String,
}

/// One server-sent event: its name (`message` when none) and data.
#[derive(Debug, Clone)]
pub struct SseEvent {
    pub event: String,
    pub data: String,
}

impl SseEvent {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.data).unwrap_or(Value::Null)
    }
}

impl Sse {
    pub async fn connect(addr: SocketAddr, path: &str) -> Sse {
        let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
        let req =
            format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n");
        stream.write_all(req.as_bytes()).await.unwrap();
        let mut raw = Vec::new();
        let split = loop {
            if let Some(p) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
                break p;
            }
            let mut buf = [0u8; 4096];
            let n = stream.read(&mut buf).await.unwrap();
            assert!(n > 0, "connection closed before the response head");
            raw.extend_from_slice(&buf[..n]);
        };
        let head = String::from_utf8_lossy(&raw[..split]).to_lowercase();
        assert!(head.starts_with("http/1.1 200"), "{head}");
        assert!(head.contains("text/event-stream"), "{head}");
        assert!(head.contains("transfer-encoding: chunked"), "{head}");
        let raw = raw[split + 4..].to_vec();
        Sse {
            stream,
            raw,
            text: String::new(),
            head,
        }
    }

    /// Moves complete chunks from `raw` to `text`; `false` at the terminating chunk.
    fn decode(&mut self) -> bool {
        loop {
            let Some(eol) = self.raw.windows(2).position(|w| w == b"\r\n") else {
                return true;
            };
            let size = std::str::from_utf8(&self.raw[..eol]).unwrap().trim();
            let n = usize::from_str_radix(size, 16).unwrap();
            if n == 0 {
                return false;
            }
            if self.raw.len() < eol + 2 + n + 2 {
                return true;
            }
            let chunk = &self.raw[eol + 2..eol + 2 + n];
            self.text.push_str(std::str::from_utf8(chunk).unwrap());
            self.raw.drain(..eol + 2 + n + 2);
        }
    }

    /// The next event (comments skipped); `None` when the stream ends or after `limit`.
    pub async fn next(&mut self, limit: Duration) -> Option<SseEvent> {
        let t0 = Instant::now();
        loop {
            while let Some(p) = self.text.find("\n\n") {
                let block: String = self.text.drain(..p + 2).collect();
                let (mut event, mut data) = ("message".to_string(), Vec::new());
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("event:") {
                        event = v.trim().to_string();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        data.push(v.strip_prefix(' ').unwrap_or(v).to_string());
                    }
                }
                if !data.is_empty() {
                    return Some(SseEvent {
                        event,
                        data: data.join("\n"),
                    });
                }
            }
            let open = self.decode();
            if self.text.contains("\n\n") {
                continue;
            }
            if !open {
                return None;
            }
            {
                let left = limit.checked_sub(t0.elapsed())?;
                let mut buf = [0u8; 4096];
                match tokio::time::timeout(left, self.stream.read(&mut buf)).await {
                    Ok(Ok(0)) | Ok(Err(_)) => return None,
                    Ok(Ok(n)) => self.raw.extend_from_slice(&buf[..n]),
                    Err(_) => return None,
                }
            }
        }
    }
}
