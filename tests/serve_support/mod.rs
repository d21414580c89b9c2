//! A test server in this process and the clients that talk to it: a bare HTTP/1.1 request over
//! TCP and a WebSocket (tokio-tungstenite).
#![allow(dead_code)]

use futures_util::{SinkExt, StreamExt};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::serve::{serve, ServeOptions};
use phasedp::solver::backend::Backend;
use serde_json::Value;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

pub type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A server on a free loopback port, stopped when dropped (or by [`TestServer::stop`]).
pub struct TestServer {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    handle: Option<tokio::task::JoinHandle<phasedp::Result<()>>>,
}

impl TestServer {
    pub async fn start(max_clients: usize, max_grid: [usize; 2]) -> TestServer {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let options = ServeOptions {
            scenario: Scenario::default(),
            max_grid,
            max_clients,
            backend: Backend::Cpu,
            allow_origins: vec!["http://allowed.example".into()],
        };
        let handle = tokio::spawn(serve(listener, options, async move {
            let _ = stopped.await;
        }));
        TestServer {
            addr,
            stop: Some(stop),
            handle: Some(handle),
        }
    }

    /// Asks the server to stop and waits until it has (at most `within`).
    pub async fn stop(mut self, within: Duration) -> phasedp::Result<()> {
        let _ = self.stop.take().unwrap().send(());
        tokio::time::timeout(within, self.handle.take().unwrap())
            .await
            .expect("the server stops in time")
            .expect("the server task")
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

/// One HTTP/1.1 request: the status and the body.
pub async fn http(addr: SocketAddr, method: &str, path: &str, body: &[u8]) -> (u16, Vec<u8>) {
    let host = format!("Host: {addr}\r\nContent-Type: application/json");
    http_with(addr, method, path, &host, body).await
}

/// [`http`] with the given header lines (`Host` included, CRLF between them).
pub async fn http_with(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &str,
    body: &[u8],
) -> (u16, Vec<u8>) {
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\n{headers}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    // A server may answer (and close) before it has read an oversized body.
    let _ = stream.write_all(body).await;
    let mut raw = Vec::new();
    let _ = stream.read_to_end(&mut raw).await;
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let status: u16 = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    let mut body = raw[split + 4..].to_vec();
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = dechunk(&body);
    }
    (status, body)
}

fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(end) = raw.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let size =
            usize::from_str_radix(std::str::from_utf8(&raw[..end]).unwrap().trim(), 16).unwrap();
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&raw[end + 2..end + 2 + size]);
        raw = &raw[end + 2 + size + 2..];
    }
}

/// A JSON request and its JSON answer.
pub async fn json(addr: SocketAddr, method: &str, path: &str, body: &Value) -> (u16, Value) {
    let (status, bytes) = http(addr, method, path, body.to_string().as_bytes()).await;
    (
        status,
        serde_json::from_slice(&bytes).expect("a JSON answer"),
    )
}

pub async fn connect(addr: SocketAddr) -> Ws {
    tokio_tungstenite::connect_async(format!("ws://{addr}/api/sim"))
        .await
        .expect("the WebSocket opens")
        .0
}

pub async fn send(ws: &mut Ws, value: &Value) {
    ws.send(Message::Text(value.to_string().into()))
        .await
        .unwrap();
}

/// The next JSON message (10 s at most), or None when the connection closed.
pub async fn recv(ws: &mut Ws) -> Option<Value> {
    recv_within(ws, Duration::from_secs(10))
        .await
        .expect("a message within 10 s")
}

/// The next JSON message within `wait`: Err on time-out, Ok(None) when the connection closed.
pub async fn recv_within(ws: &mut Ws, wait: Duration) -> Result<Option<Value>, ()> {
    loop {
        match tokio::time::timeout(wait, ws.next()).await {
            Err(_) => return Err(()),
            Ok(None) | Ok(Some(Err(_))) => return Ok(None),
            Ok(Some(Ok(Message::Text(t)))) => {
                return Ok(Some(serde_json::from_str(t.as_str()).unwrap()))
            }
            Ok(Some(Ok(Message::Close(_)))) => return Ok(None),
            Ok(Some(Ok(_))) => continue,
        }
    }
}

/// Messages until one of `kind` (returned with those before it).
pub async fn until(ws: &mut Ws, kind: &str) -> (Value, Vec<Value>) {
    let mut before = Vec::new();
    loop {
        let m = recv(ws)
            .await
            .unwrap_or_else(|| panic!("closed before a {kind} message"));
        if m["type"] == kind {
            return (m, before);
        }
        before.push(m);
    }
}

/// This process's resident memory, bytes.
pub fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096
}
