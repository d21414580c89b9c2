//! `phasedp serve`'s figures for BENCHMARKS.md, against the release binary as a user runs it:
//! - the latency from a β input to the first `state` message that reflects it (1000 inputs on
//!   loopback, median and 99th percentile);
//! - a scenario slider's round trip: the page asks for the cost-to-go at the chosen grid and the
//!   cone at 161² at once, and draws when both are back (512² and 1024², three times each);
//! - the server's resident memory idle, with 16 simulations running, and after they end.
//!
//! `cargo bench --bench serve` (the binary is built in release first: `cargo build --release`).

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::io::BufRead;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn post(addr: SocketAddr, body: &Value) -> Value {
    let body = body.to_string();
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "POST /api/solve HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(body.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).await.unwrap();
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    assert!(
        raw.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&raw[..split])
    );
    serde_json::from_slice(&raw[split + 4..]).unwrap_or(Value::Null)
}

async fn connect(addr: SocketAddr) -> Ws {
    tokio_tungstenite::connect_async(format!("ws://{addr}/api/sim"))
        .await
        .unwrap()
        .0
}

async fn send(ws: &mut Ws, v: &Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

async fn next(ws: &mut Ws) -> Value {
    loop {
        match ws.next().await.unwrap().unwrap() {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            _ => continue,
        }
    }
}

fn resident_mib(pid: u32) -> f64 {
    let statm = std::fs::read_to_string(format!("/proc/{pid}/statm")).unwrap();
    let pages: f64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096.0 / (1 << 20) as f64
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_phasedp"))
        .args(["serve", "--addr", "127.0.0.1:0", "--max-clients", "32"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("the release binary (cargo build --release)");
    let pid = child.id();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap();
    let addr: SocketAddr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        println!("phasedp serve at {addr}, resident {:.1} MiB idle", resident_mib(pid));

        // β input to the first state that shows it: a long slow run, 1000 distinct fractions.
        let mut ws = connect(addr).await;
        send(&mut ws, &json!({"type": "start", "duration": 20.0, "speed": 0.05})).await;
        while next(&mut ws).await["type"] != "plan" {}
        let mut latencies = Vec::with_capacity(1000);
        for k in 0..1000 {
            let fraction = (k % 997) as f64 / 997.0 + 1e-4;
            let t = Instant::now();
            send(&mut ws, &json!({"type": "beta", "fraction": fraction})).await;
            loop {
                let m = next(&mut ws).await;
                if m["type"] == "state" && m["fraction"].as_f64() == Some(fraction) {
                    break;
                }
            }
            latencies.push(t.elapsed().as_secs_f64() * 1e3);
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        send(&mut ws, &json!({"type": "stop"})).await;
        latencies.sort_by(f64::total_cmp);
        println!(
            "β input → state: median {:.3} ms, 99th percentile {:.3} ms, largest {:.3} ms (1000 inputs)",
            percentile(&latencies, 0.5),
            percentile(&latencies, 0.99),
            latencies[latencies.len() - 1]
        );
        drop(ws);

        // A scenario slider's round trip: the cost-to-go and the cone, at once.
        for n in [512, 1024] {
            let mut times = Vec::new();
            for rep in 0..3 {
                let set = json!({"contact.friction": 1.4 + 0.05 * rep as f64});
                let t = Instant::now();
                let solve_request = json!({"command": "solve", "set": set, "grid": [n, n]});
                let cone_request = json!({"command": "cone", "set": set, "grid": [161, 161]});
                let (solve, _cone) =
                    tokio::join!(post(addr, &solve_request), post(addr, &cone_request));
                times.push(t.elapsed().as_secs_f64());
                assert!(solve["start_cost_s"].is_number());
            }
            println!(
                "slider → new cost-to-go at {n}²: {} s",
                times.iter().map(|t| format!("{t:.2}")).collect::<Vec<_>>().join(", ")
            );
        }

        // Memory with 16 simulations running (3 s plans in real time, β moving).
        let before = resident_mib(pid);
        let mut sims = Vec::new();
        for _ in 0..16 {
            let mut ws = connect(addr).await;
            send(&mut ws, &json!({"type": "start", "duration": 3.0, "speed": 1.0})).await;
            sims.push(ws);
        }
        let mut peak: f64 = 0.0;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            for (k, ws) in sims.iter_mut().enumerate() {
                let f = ((t0.elapsed().as_millis() as usize + 37 * k) % 100) as f64 / 100.0;
                send(ws, &json!({"type": "beta", "fraction": f})).await;
                // Drain what has arrived.
                while let Ok(Some(_)) = tokio::time::timeout(Duration::from_millis(1), ws.next()).await {}
            }
            peak = peak.max(resident_mib(pid));
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        drop(sims);
        tokio::time::sleep(Duration::from_millis(500)).await;
        println!(
            "resident memory: {before:.1} MiB before, {peak:.1} MiB with 16 simulations running, {:.1} MiB after",
            resident_mib(pid)
        );
    });
    // SAFETY: kill only sends a signal to the child we started.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let _ = child.wait();
}
