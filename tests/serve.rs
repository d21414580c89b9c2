//! `phasedp serve`'s API against the library: health, a solve equal to the library's, the live
//! simulation under random β (rolling, on the plan, to the goal) and under the joysticks (it
//! slides or separates), bad input of every kind (an error, and the server stays up), the limits,
//! and a clean shutdown.
#![cfg(feature = "serve")]

mod common;
mod serve_support;

use phasedp::model::tipping::scenario::Scenario;
use phasedp::{
    jobs,
    model::tipping::live,
    progress::Silent,
    solver::{backend::Backend, dp::SolveOptions},
};
use rand::Rng;
use serde_json::{json, Value};
use serve_support::*;
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_answers() {
    let server = TestServer::start(4, [257, 257]).await;
    let (status, body) = json(server.addr, "GET", "/api/health", &Value::Null).await;
    assert_eq!(status, 200);
    assert_eq!(body["ok"], true);
    assert_eq!(body["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(body["simulations"], 0);
    let (status, page) = http(server.addr, "GET", "/", b"").await;
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&page).contains("<canvas"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_solve_is_the_librarys() {
    let server = TestServer::start(4, [257, 257]).await;
    for command in ["solve", "reach", "cone"] {
        let request =
            json!({"command": command, "set": {"contact.friction": 1.3}, "grid": [97, 65]});
        let (status, body) = json(server.addr, "POST", "/api/solve", &request).await;
        assert_eq!(status, 200, "{command}: {body}");
        let mut scenario = Scenario::default();
        scenario.apply_override("contact.friction=1.3").unwrap();
        scenario.apply_override("grid.size=[97, 65]").unwrap();
        let options = SolveOptions::default();
        let field = &body["field"];
        assert_eq!(
            field["size"],
            json!([97, 65]),
            "{command}: the field is whole at this size"
        );
        let row_major = |name: &str| -> Vec<f32> {
            field[name]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().map_or(f32::INFINITY, |x| x as f32))
                .collect()
        };
        let same = |a: &[f32], b: &[f32], what: &str| {
            assert_eq!(a.len(), b.len());
            for (k, (x, y)) in a.iter().zip(b).enumerate() {
                let both_gone = !x.is_finite() && !y.is_finite();
                assert!(
                    both_gone || x == y,
                    "{command} {what}[{k}]: {x} against {y}"
                );
            }
        };
        match command {
            "solve" => {
                let r = jobs::solve::solve(&scenario, &options, &Backend::Cpu, &Silent).unwrap();
                assert_eq!(body["start_cost_s"].as_f64(), r.start_cost_s);
                same(&row_major("value"), &r.value(), "value");
            }
            "reach" => {
                let r = jobs::reach::reach(
                    &scenario,
                    &options,
                    jobs::reach::Budget::default(),
                    &Backend::Cpu,
                    &Silent,
                )
                .unwrap();
                same(&row_major("time_to_go"), &r.time_to_go(), "time_to_go");
                same(
                    &row_major("time_to_come"),
                    &r.time_to_come(),
                    "time_to_come",
                );
                assert_eq!(body["areas"], r.summary()["areas"]);
            }
            _ => {
                let r = jobs::cone::cone(&scenario, &Backend::Cpu, &Silent).unwrap();
                let lib = r.summary();
                assert_eq!(body["feasible_fraction"], lib["feasible_fraction"]);
            }
        }
        let url = body["image"].as_str().expect("an image URL");
        let (status, png) = http(server.addr, "GET", url, b"").await;
        assert_eq!(status, 200);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{command}: {url} is a PNG");
    }
}

/// The `set` object of a scenario's physical keys.
fn set_of(s: &Scenario) -> Value {
    json!({
        "block.length": s.block.length,
        "block.width": s.block.width,
        "contact.friction": s.contact.friction,
        "world.gravity": s.world.gravity,
        "palm.max_accel": s.palm.max_accel,
    })
}

/// Plays a run to its end while sending β at random every few milliseconds; checks every state
/// on the way. Returns the `done` message and the number of states.
async fn play_under_random_beta(
    ws: &mut Ws,
    start: Value,
    tolerance: f64,
    rng: &mut impl Rng,
) -> (Value, usize) {
    send(ws, &start).await;
    let (plan, _) = until(ws, "plan").await;
    let duration = plan["duration"].as_f64().unwrap();
    assert!(duration > 0.0);
    let mut states = 0;
    loop {
        let fraction: f64 = rng.random_range(0.0..=1.0);
        send(ws, &json!({"type": "beta", "fraction": fraction})).await;
        let wait = Duration::from_millis(rng.random_range(1..15));
        while let Ok(m) = recv_within(ws, wait).await {
            let m = m.expect("the connection stays open");
            match m["type"].as_str() {
                Some("state") => {
                    states += 1;
                    assert_eq!(m["mode"], "rolling", "{m}");
                    assert_eq!(m["control"], "beta");
                    let error =
                        (m["theta"].as_f64().unwrap() - m["plan_theta"].as_f64().unwrap()).abs();
                    assert!(error < tolerance, "θ {error} rad off the plan: {m}");
                    let [lo, hi] = [0, 1].map(|k| m["beta_interval"][k].as_f64().unwrap());
                    let beta = m["beta"].as_f64().unwrap();
                    assert!(
                        lo - 1e-9 <= beta && beta <= hi + 1e-9,
                        "β {beta} outside [{lo}, {hi}]"
                    );
                    let margin = m["friction_margin"].as_f64().unwrap();
                    assert!(
                        m["normal_force_n"].as_f64().unwrap() >= 0.0 && margin >= -2e-3,
                        "{m}"
                    );
                }
                Some("done") => return (m, states),
                Some("plan") => {}
                _ => panic!("unexpected {m}"),
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn any_beta_keeps_the_block_rolling_on_the_plan_to_the_goal() {
    let server = TestServer::start(4, [257, 257]).await;
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    while scenarios.len() < 3 {
        let s = common::random_scenario(&mut rng);
        // The page plans with the robot's margins; the plan with slack (1.6 T*) must exist: a
        // block whose cone does not allow cruising near the goal has none that long (seed
        // 12461024737535401269: at most 1.43 s of 2.01 s), and the server refuses it.
        let robot = s.for_robot();
        let model = phasedp::model::TippingModel::new(&robot);
        let slack = common::bang_bang_optimum(&robot).is_some_and(|(t, _, _)| {
            phasedp::model::tipping::plan::with_duration(&model, &robot, 1.6 * t).is_ok()
        });
        if slack {
            scenarios.push(s);
        }
    }
    let mut ws = connect(server.addr).await;
    for (k, s) in scenarios.iter().enumerate() {
        // The time-optimal plan on the canonical block (the closed loop lags its clock there by
        // up to 5.3e-3 rad; on generated blocks it can arrive too fast, a known limit), and a
        // plan with slack on each.
        let runs = match k {
            0 => vec![
                (Value::Null, 1e-2),
                (json!(1.6), live::TRACKING_TOLERANCE_RAD),
            ],
            _ => vec![(json!(1.6), live::TRACKING_TOLERANCE_RAD)],
        };
        for (factor, tolerance) in runs {
            let start = json!({"type": "start", "set": set_of(s), "duration": null,
                               "duration_factor": factor, "speed": 2.0});
            let (done, states) =
                play_under_random_beta(&mut ws, start.clone(), tolerance, &mut rng).await;
            assert_eq!(done["reached_goal"], true, "{start}: {done}");
            assert!(done["max_theta_error"].as_f64().unwrap() < tolerance);
            assert!(states > 5, "{start}: only {states} states");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn states_stream_at_thirty_hertz_or_more() {
    let server = TestServer::start(4, [257, 257]).await;
    let mut ws = connect(server.addr).await;
    send(
        &mut ws,
        &json!({"type": "start", "duration_factor": 2.0, "speed": 0.5}),
    )
    .await;
    let (plan, _) = until(&mut ws, "plan").await;
    let t0 = Instant::now();
    let (done, states) = until(&mut ws, "done").await;
    let wall = t0.elapsed().as_secs_f64();
    let expected = plan["duration"].as_f64().unwrap() / 0.5;
    assert!(wall > 0.8 * expected, "{wall} s for a {expected} s run");
    // The first state comes with the plan; the rest by the clock.
    let rate = states.len() as f64 / wall;
    assert!(rate >= 30.0, "{rate} states a second");
    assert_eq!(done["reached_goal"], true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_two_joysticks_to_one_side_make_the_block_slide_or_fly() {
    let server = TestServer::start(4, [257, 257]).await;
    let mut ws = connect(server.addr).await;
    for accel in [[1.0, 0.0], [-1.0, 0.0]] {
        send(
            &mut ws,
            &json!({"type": "start", "duration_factor": 1.5, "speed": 1.0}),
        )
        .await;
        until(&mut ws, "plan").await;
        // Let it tip a little under β, then full acceleration one way.
        loop {
            let (m, _) = until(&mut ws, "state").await;
            if m["t"].as_f64().unwrap() > 0.1 {
                break;
            }
        }
        let a1 = Scenario::default().palm.max_accel[0];
        send(
            &mut ws,
            &json!({"type": "palm", "accel": [accel[0] * a1, accel[1]]}),
        )
        .await;
        let (done, states) = until(&mut ws, "done").await;
        let modes: Vec<&str> = states.iter().filter_map(|m| m["mode"].as_str()).collect();
        assert!(
            modes.iter().any(|m| *m == "sliding" || *m == "separated"),
            "{accel:?}: modes {modes:?}"
        );
        assert!(states.iter().any(|m| m["control"] == "palm"));
        assert_eq!(done["reached_goal"], false, "{done}");
    }
}

/// Sends `text` and expects an `error` message naming `word`.
async fn refused(ws: &mut Ws, text: &str, word: &str) {
    use futures_util::SinkExt;
    ws.send(tokio_tungstenite::tungstenite::Message::Text(text.into()))
        .await
        .unwrap();
    // States of a run under way may come first.
    let m = loop {
        let m = recv(ws).await.expect("the connection stays open");
        if m["type"] != "state" {
            break m;
        }
    };
    assert_eq!(m["type"], "error", "{text}: {m}");
    let sentence = m["message"].as_str().unwrap();
    assert!(
        sentence.contains(word),
        "{text}: `{sentence}` does not name {word}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_messages_get_errors_and_the_connection_stays_open() {
    let server = TestServer::start(4, [257, 257]).await;
    let mut ws = connect(server.addr).await;
    refused(&mut ws, r#"{"type": "beta", "fraction": 0.5}"#, "start").await;
    refused(&mut ws, "not json", "JSON").await;
    refused(&mut ws, "[1, 2]", "object").await;
    refused(&mut ws, r#"{"type": "jump"}"#, "jump").await;
    refused(&mut ws, r#"{"type": 5}"#, "must be a string").await;
    refused(&mut ws, r#"{"fraction": 0.5}"#, "needs a \"type\"").await;
    // A misspelt key is refused, not ignored (a misspelt duration would play the optimum).
    refused(&mut ws, r#"{"type": "start", "duraton": 2.5}"#, "duraton").await;
    refused(&mut ws, r#"{"type": "stop", "now": true}"#, "now").await;
    // Every job a client starts obeys --max-grid: a plan may fall back to the DP on its grid.
    refused(
        &mut ws,
        r#"{"type": "start", "set": {"grid.size": [4097, 4097]}}"#,
        "257x257",
    )
    .await;
    refused(
        &mut ws,
        r#"{"type": "start", "set": {"contact.friction": -1}}"#,
        "contact.friction",
    )
    .await;
    refused(
        &mut ws,
        r#"{"type": "start", "set": {"output": "/etc/passwd"}}"#,
        "output",
    )
    .await;
    refused(&mut ws, r#"{"type": "start", "duration": -2}"#, "duration").await;
    refused(&mut ws, r#"{"type": "start", "speed": 1e9}"#, "speed").await;
    send(
        &mut ws,
        &json!({"type": "start", "duration_factor": 1.5, "speed": 0.25}),
    )
    .await;
    until(&mut ws, "plan").await;
    refused(&mut ws, r#"{"type": "beta", "fraction": NaN}"#, "JSON").await;
    refused(
        &mut ws,
        r#"{"type": "beta", "fraction": "NaN"}"#,
        "fraction",
    )
    .await;
    refused(&mut ws, r#"{"type": "beta", "fraction": 1.5}"#, "fraction").await;
    refused(&mut ws, r#"{"type": "beta"}"#, "fraction").await;
    refused(&mut ws, r#"{"type": "palm", "accel": [1]}"#, "accel").await;
    refused(&mut ws, r#"{"type": "palm", "accel": "up"}"#, "accel").await;
    refused(
        &mut ws,
        r#"{"type": "push", "theta_dot": 1e9}"#,
        "theta_dot",
    )
    .await;
    // Every input gets a reply: a speed, a push.
    for text in [
        r#"{"type": "speed", "speed": 0.5}"#,
        r#"{"type": "push", "theta_dot": 0.1}"#,
    ] {
        send(&mut ws, &serde_json::from_str::<Value>(text).unwrap()).await;
        until(&mut ws, "state").await;
    }
    // Still running: a stop ends it with `done`.
    send(&mut ws, &json!({"type": "stop"})).await;
    let (done, _) = until(&mut ws, "done").await;
    assert_eq!(done["reason"], "stopped");
    // A message over the limit closes the connection with 1009 and a reason.
    {
        use futures_util::{SinkExt, StreamExt};
        use tokio_tungstenite::tungstenite::Message;
        let mut other = connect(server.addr).await;
        let big = format!(r#"{{"type": "stop", "pad": "{}"}}"#, "x".repeat(20 * 1024));
        other.send(Message::Text(big.into())).await.unwrap();
        let frame = loop {
            match tokio::time::timeout(Duration::from_secs(10), other.next()).await {
                Ok(Some(Ok(Message::Close(frame)))) => break frame,
                Ok(Some(Ok(_))) => continue,
                other => panic!("no close frame: {other:?}"),
            }
        };
        let frame = frame.expect("a close frame with a code");
        assert_eq!(u16::from(frame.code), 1009);
        assert!(frame.reason.contains("16384 bytes"), "{}", frame.reason);
    }
    // A far larger one closes that connection too (the WebSocket's own limit); the server
    // stays up.
    let big = format!(
        r#"{{"type": "beta", "fraction": 0.5, "pad": "{}"}}"#,
        "x".repeat(64 * 1024)
    );
    let _ = futures_util::SinkExt::send(
        &mut ws,
        tokio_tungstenite::tungstenite::Message::Text(big.into()),
    )
    .await;
    let (status, body) = json(server.addr, "GET", "/api/health", &Value::Null).await;
    assert_eq!((status, &body["ok"]), (200, &json!(true)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_get_one_sentence_and_400() {
    let server = TestServer::start(4, [257, 257]).await;
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (br#"{"grid": [513, 513]}"#.to_vec(), "257x257"),
        (br#"{"grid": [65, 1000000]}"#.to_vec(), "grid"),
        (
            br#"{"set": {"grid.size": [4096, 4096]}}"#.to_vec(),
            "257x257",
        ),
        (br#"{"grid": "big"}"#.to_vec(), "grid"),
        (br#"{"command": "rm"}"#.to_vec(), "command"),
        (br#"{"set": {"contact.friction": NaN}}"#.to_vec(), "JSON"),
        (
            br#"{"set": {"contact.friction": "1e999"}}"#.to_vec(),
            "contact.friction",
        ),
        (br#"{"set": {"config": "/etc/passwd"}}"#.to_vec(), "config"),
        (br#"{"out": "/tmp"}"#.to_vec(), "out"),
        (b"[]".to_vec(), "object"),
        (vec![b' '; 200 * 1024], "bytes"),
    ];
    for (body, word) in cases {
        let (status, answer) = http(server.addr, "POST", "/api/solve", &body).await;
        let shown = String::from_utf8_lossy(&body[..body.len().min(60)]).to_string();
        assert_eq!(status, 400, "{shown}: {}", String::from_utf8_lossy(&answer));
        let answer: Value = serde_json::from_slice(&answer).expect("a JSON error");
        let sentence = answer["error"].as_str().expect("an error sentence");
        assert!(
            sentence.contains(word),
            "{shown}: `{sentence}` does not name {word}"
        );
    }
    let long = format!("/api/image/{}.png", "7".repeat(60_000));
    for path in [
        "/api/image/999.png",
        "/api/image/..%2F..%2Fetc%2Fpasswd",
        "/nothing",
        long.as_str(),
    ] {
        let (status, body) = http(server.addr, "GET", path, b"").await;
        assert_eq!(status, 404, "{}", &path[..path.len().min(60)]);
        // A JSON sentence that echoes at most a cut of what was asked.
        let answer: Value = serde_json::from_slice(&body).expect("a JSON error");
        assert!(answer["error"].as_str().unwrap().len() < 300);
    }
    // A wrong method: 405 with a JSON sentence.
    let (status, body) = http(server.addr, "DELETE", "/api/solve", b"").await;
    assert_eq!(status, 405);
    let answer: Value = serde_json::from_slice(&body).expect("a JSON error");
    assert!(answer["error"].as_str().unwrap().contains("method"));
    let (status, body) = json(server.addr, "GET", "/api/health", &Value::Null).await;
    assert_eq!((status, &body["ok"]), (200, &json!(true)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulations_beyond_the_limit_are_refused_and_a_disconnect_frees_one() {
    let server = TestServer::start(2, [257, 257]).await;
    let mut a = connect(server.addr).await;
    let mut b = connect(server.addr).await;
    for ws in [&mut a, &mut b] {
        send(
            ws,
            &json!({"type": "start", "duration_factor": 3.0, "speed": 0.1}),
        )
        .await;
        until(ws, "plan").await;
    }
    let mut c = connect(server.addr).await;
    let m = recv(&mut c).await.expect("an error before closing");
    assert_eq!(m["type"], "error");
    assert!(m["message"].as_str().unwrap().contains("at most 2"), "{m}");
    drop(a); // mid-run
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let (_, h) = json(server.addr, "GET", "/api/health", &Value::Null).await;
        if h["simulations"] == 1 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the dropped simulation is still counted: {h}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut d = connect(server.addr).await;
    send(&mut d, &json!({"type": "start"})).await;
    let (plan, _) = until(&mut d, "plan").await;
    assert!(plan["duration"].as_f64().unwrap() > 0.0);
    drop(b);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_the_simulations_and_returns() {
    let server = TestServer::start(4, [257, 257]).await;
    let mut ws = connect(server.addr).await;
    send(
        &mut ws,
        &json!({"type": "start", "duration_factor": 5.0, "speed": 0.05}),
    )
    .await;
    until(&mut ws, "plan").await;
    server
        .stop(Duration::from_secs(5))
        .await
        .expect("a clean shutdown");
    // The simulation's connection ends too.
    loop {
        match recv_within(&mut ws, Duration::from_secs(5)).await {
            Ok(None) => break,
            Ok(Some(_)) => continue,
            Err(()) => panic!("the connection is still open after shutdown"),
        }
    }
}

#[test]
fn the_command_line_refuses_bad_limits_and_serves_until_interrupted() {
    let dir = tempfile::tempdir().unwrap();
    common::assert_bad_inputs(
        dir.path(),
        &["serve"],
        &[
            (&["--max-grid", "1x512"], "--max-grid"),
            (&["--max-grid", "big"], "--max-grid"),
            (&["--max-clients", "0"], "--max-clients"),
            (&["--addr", "localhost"], "--addr"),
            (&["--set", "contact.friction=-1"], "contact.friction"),
        ],
        None,
    );
    // A free port; the URL on the first line; Ctrl-C (SIGINT) stops it cleanly.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_phasedp"))
        .args(["serve", "--addr", "127.0.0.1:0"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://127.0.0.1:"))
        .unwrap_or_else(|| panic!("no URL in `{line}`"));
    let addr: std::net::SocketAddr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .unwrap();
    let body = tokio::runtime::Runtime::new().unwrap().block_on(json(
        addr,
        "GET",
        "/api/health",
        &Value::Null,
    ));
    assert_eq!(body.1["ok"], true);
    // SAFETY: kill only sends a signal to the child we started.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("stopped"));
    assert!(!dir.path().join("out").exists(), "serve wrote files");
}

/// The DNS-rebinding and cross-site doors: a request must name the server as its Host, and a
/// page's Origin must be the server's own (or one it was told to allow).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foreign_hosts_and_origins_are_refused_with_403() {
    let server = TestServer::start(4, [65, 65]).await;
    let addr = server.addr;
    let port = addr.port();
    let solve = br#"{"command": "cone", "grid": [33, 33]}"#;
    let cases: Vec<(String, u16, &str)> = vec![
        (format!("Host: {addr}"), 200, ""),
        (format!("Host: localhost:{port}"), 200, ""),
        ("Host: evil.example".into(), 403, "Host"),
        (format!("Host: evil.example:{port}"), 403, "Host"),
        (format!("Host: 127.0.0.1:{}", port ^ 1), 403, "Host"),
        (format!("Host: {addr}\r\nOrigin: http://{addr}"), 200, ""),
        (
            format!("Host: {addr}\r\nOrigin: http://evil.example"),
            403,
            "--allow-origin",
        ),
        (
            format!("Host: {addr}\r\nOrigin: null"),
            403,
            "--allow-origin",
        ),
        (
            format!("Host: {addr}\r\nOrigin: http://allowed.example"),
            200,
            "",
        ),
    ];
    for (headers, want, word) in cases {
        // A cross-site form or fetch sends text/plain: refused by the same check.
        for kind in ["application/json", "text/plain"] {
            let headers = format!("{headers}\r\nContent-Type: {kind}");
            let (status, body) = http_with(addr, "POST", "/api/solve", &headers, solve).await;
            let text = String::from_utf8_lossy(&body);
            assert_eq!(status, want, "{headers}: {text}");
            if want == 403 {
                let answer: Value = serde_json::from_slice(&body).expect("a JSON error");
                assert!(answer["error"].as_str().unwrap().contains(word), "{text}");
            }
        }
    }
    // The WebSocket's upgrade from a foreign page.
    let upgrade = format!(
        "Host: {addr}\r\nOrigin: http://evil.example\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ=="
    );
    let (status, _) = http_with(addr, "GET", "/api/sim", &upgrade, b"").await;
    assert_eq!(status, 403);
}
