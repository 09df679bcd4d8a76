//! Helpers shared by the end-to-end tests: a fresh data directory, the service on a loopback
//! port (in this process with [`spawn_app`], or the real binary with [`start_binary`]), and
//! an HTTP client of it ([`Api`], on reqwest) with a server-sent-events reader.
// Each test target uses a part of these.
#![allow(dead_code)]

use std::net::{Ipv4Addr, SocketAddr};
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mudcrack_service::serve::{self, ServeConfig, ServeError};
use reqwest::header::{ACCEPT, CONTENT_TYPE, HeaderMap};
use reqwest::{Method, Response};
use serde_json::{Value, json};

pub const TINY_BASE: &str =
    r#"{"sample.length_mm": 6, "sample.height_mm": 3, "drying.w_final_pct": 25}"#;

pub fn tiny_base() -> Value {
    serde_json::from_str(TINY_BASE).unwrap()
}

/// The `mudcrack` binary under test, with the tests' own cache: `run` keeps packings in the
/// user's cache by default (`$XDG_CACHE_HOME/mudcrack/packings`), and a test must not write
/// there. Every test starts the binary through this (`.ci/run` checks that none does
/// otherwise).
pub fn mudcrack_command() -> std::process::Command {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_mudcrack"));
    cmd.env(
        "XDG_CACHE_HOME",
        Path::new(env!("CARGO_TARGET_TMPDIR")).join("mudcrack-test-cache"),
    );
    cmd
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

/// The test defaults of a service on `dir`: loopback port 0 (every test its own port),
/// short leases and a quick poll so that the tests do not wait on the production timings.
pub fn config(dir: &Path, workers: usize) -> ServeConfig {
    let mut cfg = ServeConfig::new(dir.to_path_buf());
    cfg.bind = "127.0.0.1:0".parse().unwrap();
    cfg.split = mudcrack_service::exec::pool::Split::Fixed { workers };
    cfg.lease_secs = 5.0;
    cfg.poll = Duration::from_millis(50);
    cfg
}

/// The service started in this process (normally on a [`config`], port 0) with a client of
/// it; derefs to that client, so `app.get_json(..)` reads as a request to the app.
#[derive(Debug)]
pub struct TestApp {
    pub api: Api,
    running: serve::Running,
}

impl Deref for TestApp {
    type Target = Api;
    fn deref(&self) -> &Api {
        &self.api
    }
}

impl TestApp {
    /// Stops the service gracefully: running cases go back to the queue.
    pub async fn stop(self) -> Result<(), ServeError> {
        self.running.stop().await
    }
}

/// Starts the service as `cfg` says and returns once it listens.
pub async fn spawn_app(cfg: ServeConfig) -> TestApp {
    let running = serve::start(cfg).await.expect("the service starts");
    TestApp {
        api: Api::new(running.addr),
        running,
    }
}

/// Starts `mudcrack` as `cmd` describes (a `serve` on port 0, stdout left to this function)
/// and returns it with a client of the address from its first line, `listening on ADDR`.
pub fn start_binary(mut cmd: std::process::Command) -> (std::process::Child, Api) {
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
    (child, Api::new(addr))
}

/// A client of one running service. Cheap to clone (the connection pool is shared), so a
/// spawned task can take its own copy.
#[derive(Debug, Clone)]
pub struct Api {
    /// Where the service listens; one bound to all interfaces is reached on loopback.
    pub addr: SocketAddr,
    client: reqwest::Client,
}

/// One response, read to its end.
#[derive(Debug)]
pub struct Reply {
    pub status: u16,
    pub headers: HeaderMap,
    pub body: Vec<u8>,
}

impl Reply {
    /// A header's value, `""` when absent.
    pub fn header(&self, name: &str) -> &str {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
    }

    /// The body as JSON, `Null` when it is not JSON (the status then tells what happened).
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }
}

impl Api {
    pub fn new(addr: SocketAddr) -> Api {
        let addr = if addr.ip().is_unspecified() {
            SocketAddr::from((Ipv4Addr::LOCALHOST, addr.port()))
        } else {
            addr
        };
        // Every request goes to loopback: a developer's http_proxy must not reroute it.
        let client = reqwest::Client::builder()
            .no_proxy()
            .build()
            .expect("a plain HTTP client builds");
        Api { addr, client }
    }

    /// `http://ADDR`, for tools (curl, `mudcrack report`) that take the service's URL.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// One request with `body` (sent as JSON, byte for byte: the tests also send malformed
    /// JSON) and extra `headers`; the whole response.
    pub async fn request(
        &self,
        method: &str,
        path: &str,
        body: Option<&[u8]>,
        headers: &[(&str, &str)],
    ) -> Reply {
        let method = Method::from_bytes(method.as_bytes()).unwrap();
        let mut req = self
            .client
            .request(method, format!("{}{path}", self.url()))
            .header(CONTENT_TYPE, "application/json")
            .body(body.unwrap_or_default().to_vec());
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let resp = req.send().await.unwrap_or_else(|e| panic!("{path}: {e}"));
        let status = resp.status().as_u16();
        let headers = resp.headers().clone();
        let body = resp.bytes().await.unwrap().to_vec();
        Reply {
            status,
            headers,
            body,
        }
    }

    /// GET `path`: status and body.
    pub async fn get_bytes(&self, path: &str) -> (u16, Vec<u8>) {
        let r = self.request("GET", path, None, &[]).await;
        (r.status, r.body)
    }

    /// GET `path`: status and the body as JSON (`Null` when it is not JSON).
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let r = self.request("GET", path, None, &[]).await;
        (r.status, r.json())
    }

    /// POST `body` to `path`: status and the answer as JSON (`Null` when it is not JSON).
    pub async fn post_json(&self, path: &str, body: &[u8]) -> (u16, Value) {
        let r = self.request("POST", path, Some(body), &[]).await;
        (r.status, r.json())
    }

    /// Submits a sweep that must be accepted; its id.
    pub async fn submit(&self, spec: Value) -> i64 {
        let (st, v) = self
            .post_json("/api/sweeps", spec.to_string().as_bytes())
            .await;
        assert_eq!(st, 201, "{v}");
        v["id"].as_i64().unwrap()
    }

    /// Polls a sweep until no case is queued or running.
    pub async fn wait_finished(&self, id: i64, limit: Duration) -> Value {
        let t0 = Instant::now();
        loop {
            let (st, v) = self.get_json(&format!("/api/sweeps/{id}")).await;
            assert_eq!(st, 200, "{v}");
            if v["finished"] == json!(true) {
                return v;
            }
            assert!(t0.elapsed() < limit, "sweep {id} did not finish: {v}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Polls case `id` until its status is `status`, within `limit`; returns the case.
    pub async fn wait_case_status(&self, id: i64, status: &str, limit: Duration) -> Value {
        let t0 = Instant::now();
        loop {
            let (_, c) = self.get_json(&format!("/api/cases/{id}")).await;
            if c["status"] == status {
                return c;
            }
            assert!(t0.elapsed() < limit, "case {id} is not {status}: {c}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Subscribes to the event stream at `path` (`/api/events?...`).
    pub async fn events(&self, path: &str) -> Sse {
        let resp = self
            .client
            .get(format!("{}{path}", self.url()))
            .header(ACCEPT, "text/event-stream")
            .send()
            .await
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        let head = format!("{:?} {:?}", resp.status(), resp.headers());
        assert_eq!(resp.status(), 200, "{head}");
        let header = |name| resp.headers().get(name).and_then(|v| v.to_str().ok());
        assert!(
            header("content-type").is_some_and(|t| t.starts_with("text/event-stream")),
            "{head}"
        );
        // Streamed as it happens, not buffered to a length known in advance.
        assert_eq!(header("transfer-encoding"), Some("chunked"), "{head}");
        Sse {
            resp,
            buf: Vec::new(),
        }
    }
}

/// A subscriber of `/api/events`: reads the streamed body as it comes (reqwest's
/// `Response::chunk`) and splits it into server-sent events.
#[derive(Debug)]
pub struct Sse {
    resp: Response,
    /// Body bytes not yet split into events.
    buf: Vec<u8>,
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
    /// The next event (comments skipped); `None` when the stream ends or after `limit`.
    pub async fn next(&mut self, limit: Duration) -> Option<SseEvent> {
        let t0 = Instant::now();
        loop {
            // Events end with a blank line; split on bytes, as a chunk may end inside a
            // multi-byte character.
            while let Some(p) = self.buf.windows(2).position(|w| w == b"\n\n") {
                let block: Vec<u8> = self.buf.drain(..p + 2).collect();
                if let Some(e) = parse_event(std::str::from_utf8(&block).unwrap()) {
                    return Some(e);
                }
            }
            let left = limit.checked_sub(t0.elapsed())?;
            match tokio::time::timeout(left, self.resp.chunk()).await {
                Ok(Ok(Some(chunk))) => self.buf.extend_from_slice(&chunk),
                // The end of the stream, a broken connection or the time limit.
                Ok(Ok(None)) | Ok(Err(_)) | Err(_) => return None,
            }
        }
    }
}

/// One event's lines; `None` for a block of comments only (the keep-alives).
fn parse_event(block: &str) -> Option<SseEvent> {
    let (mut event, mut data) = ("message".to_string(), Vec::new());
    for line in block.lines() {
        if let Some(v) = line.strip_prefix("event:") {
            event = v.trim().to_string();
        } else if let Some(v) = line.strip_prefix("data:") {
            data.push(v.strip_prefix(' ').unwrap_or(v).to_string());
        }
    }
    (!data.is_empty()).then(|| SseEvent {
        event,
        data: data.join("\n"),
    })
}

/// The temporaries (`.*.tmp`) left in a directory.
pub fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|it| {
            it.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with('.') && n.ends_with(".tmp"))
                .collect()
        })
        .unwrap_or_default()
}

/// `PRAGMA integrity_check` of a data directory's database: `ok` when sound.
pub async fn integrity_check(dir: &Path) -> String {
    let db = mudcrack_service::queue::open(dir).await.unwrap();
    let row: (String,) = sqlx::query_as("PRAGMA integrity_check")
        .fetch_one(&db)
        .await
        .unwrap();
    db.close().await;
    row.0
}
