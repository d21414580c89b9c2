//! The WebSocket `/api/sim`: one controllable simulation ([`crate::jobs::Live`]) per connection,
//! stepped in (scaled) real time and streamed at [`STREAM_HZ`].
//!
//! Client to server, one JSON object a message:
//! - `{"type": "start", "set": {key: value}, "duration": s | null, "duration_factor": k,
//!   "speed": x}`: a plan of `duration` seconds, or `k` × T*, or time-optimal (neither), run at
//!   `x` times real time (default 1, from 0.01 to 4); replaces a run under way;
//! - `{"type": "beta", "fraction": f}`: β at `f` (0 to 1) of its interval; back from the joysticks;
//! - `{"type": "palm", "accel": [ax, ay]}`: the two joysticks, m/s², no guarantee;
//! - `{"type": "push", "theta_dot": d}`: the block's spin changes by `d` rad/s at once (a
//!   disturbance; in β mode the closed loop takes the block back to the plan);
//! - `{"type": "pause"}`, `{"type": "resume"}`, `{"type": "speed", "speed": x}`;
//! - `{"type": "stop"}`.
//!
//! Server to client: `{"type": "plan", ...}` once a run starts (its samples, for the phase
//! plane, and the margins it keeps), `{"type": "state", ...}` ([`crate::jobs::Snapshot`]) on every tick and at once after
//! every input, `{"type": "done", "reached_goal", "t", "reason", "max_theta_error"}`, and
//! `{"type": "error", "message"}` for a message it cannot take (the connection stays open).

use super::AppState;
use crate::error::{Error, Result};
use crate::jobs::Live;
use axum::extract::ws::{Message, WebSocket};
use serde_json::{json, Map, Value};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `state` messages per second while a run plays.
pub const STREAM_HZ: u64 = 60;
/// The most plan samples a `plan` message carries.
pub const PLAN_SAMPLES: usize = 400;
/// Simulated time per tick is at most this many wall seconds' worth (a stalled connection does
/// not come back to a burst of physics).
const MAX_TICK_S: f64 = 0.1;

/// One run on a connection.
struct Run {
    live: Live,
    speed: f64,
    paused: bool,
    last: Instant,
}

/// Counts a connection's simulation while it lasts.
struct Counted(Arc<AppState>);

impl Drop for Counted {
    fn drop(&mut self) {
        if self.0.simulations.fetch_sub(1, Ordering::SeqCst) == 1 {
            give_memory_back();
        }
    }
}

/// When the last simulation ends, hands the allocator's free pages back to the system (glibc
/// keeps them in its per-thread arenas otherwise, and the server's memory would stay at its
/// peak).
fn give_memory_back() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free memory; it has no preconditions.
    unsafe {
        libc::malloc_trim(0);
    }
}

async fn send(socket: &mut WebSocket, value: Value) -> bool {
    socket
        .send(Message::Text(value.to_string().into()))
        .await
        .is_ok()
}

/// A close frame with its code and reason (RFC 6455 §7.4: 1000 normal, 1001 going away, 1009
/// too big, 1013 try again later).
fn close(code: u16, reason: &str) -> Message {
    Message::Close(Some(axum::extract::ws::CloseFrame {
        code,
        reason: reason.to_string().into(),
    }))
}

fn error_message(sentence: impl std::fmt::Display) -> Value {
    json!({"type": "error", "message": sentence.to_string()})
}

/// Serves one connection until the client closes it or the server shuts down.
pub(crate) async fn session(mut socket: WebSocket, state: Arc<AppState>) {
    let Ok(_permit) = state.sim_slots.clone().try_acquire_owned() else {
        let sentence = format!(
            "this server runs at most {} simulations at once (phasedp serve --max-clients); try again when one ends",
            state.max_clients
        );
        send(&mut socket, error_message(sentence)).await;
        // (A closing handshake, and the client sees the connection end.)
        let _ = socket
            .send(close(1013, "too many simulations at once; try again later"))
            .await;
        return;
    };
    state.simulations.fetch_add(1, Ordering::SeqCst);
    let _counted = Counted(state.clone());
    let mut shutdown = state.shutdown.clone();
    let mut run: Option<Run> = None;
    let mut tick = tokio::time::interval(Duration::from_micros(1_000_000 / STREAM_HZ));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut closing = close(1000, "the simulation is closed");
    loop {
        let replies = tokio::select! {
            message = socket.recv() => match message {
                None | Some(Ok(Message::Close(_))) => break,
                Some(Err(e)) => {
                    closing = close(1009, &format!("the message could not be taken ({e}); messages are at most {} bytes", super::MAX_MESSAGE_BYTES));
                    break;
                }
                Some(Ok(Message::Text(text))) if text.len() > super::MAX_MESSAGE_BYTES => {
                    closing = close(1009, &format!("a message is at most {} bytes", super::MAX_MESSAGE_BYTES));
                    break;
                }
                Some(Ok(Message::Text(text))) => match handle(&state, &mut run, text.as_str()).await {
                    Ok(replies) => replies,
                    Err(e) => vec![error_message(e)],
                },
                Some(Ok(Message::Binary(_))) => {
                    vec![error_message("messages must be JSON text, not binary")]
                }
                Some(Ok(_)) => Vec::new(),
            },
            _ = tick.tick() => advance(&mut run),
            _ = shutdown.changed() => {
                closing = close(1001, "the server is shutting down");
                break;
            }
        };
        for reply in replies {
            if !send(&mut socket, reply).await {
                return;
            }
        }
    }
    let _ = socket.send(closing).await;
}

/// Plays a tick of the run: its state, and `done` when it ends.
fn advance(run: &mut Option<Run>) -> Vec<Value> {
    let Some(r) = run.as_mut() else {
        return Vec::new();
    };
    let now = Instant::now();
    let wall = (now - r.last).as_secs_f64().min(MAX_TICK_S);
    r.last = now;
    if r.paused {
        return Vec::new();
    }
    r.live.advance(wall * r.speed);
    let mut out = vec![state_message(&r.live)];
    if let Some(finish) = r.live.finished() {
        out.push(done_message(&r.live, finish));
        *run = None;
    }
    out
}

fn state_message(live: &Live) -> Value {
    let mut v = serde_json::to_value(live.snapshot()).unwrap_or(Value::Null);
    if let Value::Object(map) = &mut v {
        map.insert("type".into(), json!("state"));
    }
    v
}

fn done_message(live: &Live, finish: &crate::jobs::Finish) -> Value {
    json!({
        "type": "done",
        "reached_goal": finish.reached_goal,
        "t": finish.t,
        "reason": finish.reason,
        "max_theta_error": live.snapshot().max_theta_error,
    })
}

/// The plan's samples for the page: `[t, θ, θ̇]`, at most [`PLAN_SAMPLES`] evenly in time.
fn plan_message(live: &Live) -> Value {
    let plan = live.plan();
    let duration = plan.duration();
    let n = PLAN_SAMPLES.min(plan.points.len()).max(1);
    let mut points = Vec::with_capacity(n);
    for k in 0..n {
        let t = if n == 1 {
            0.0
        } else {
            duration * k as f64 / (n - 1) as f64
        };
        let i = plan.points.partition_point(|p| p.t <= t).saturating_sub(1);
        let p = plan.points[i];
        points.push(json!([t, p.theta, p.theta_dot]));
    }
    json!({
        "type": "plan",
        "duration": duration,
        "kind": plan.kind.describe(),
        "points": points,
        "switch": plan.switch,
        "margins": live.scenario().margin,
    })
}

/// The messages a client sends, typed: each takes exactly its keys (a misspelt `duraton` is
/// refused, not ignored), numbers as numbers. On the wire the `"type"` key names the variant;
/// [`handle`] reads it as the external tag, so that a refusal names the key at fault.
#[derive(serde::Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
enum ClientMessage {
    /// Plan (from the server's scenario with `set`) and run.
    Start {
        /// Scenario keys and values.
        #[serde(default)]
        set: Option<Map<String, Value>>,
        /// A plan of this many seconds (null: the optimum).
        #[serde(default)]
        duration: Option<f64>,
        /// A plan of this multiple of T*.
        #[serde(default)]
        duration_factor: Option<f64>,
        /// Times real time, 0.01 to 4.
        #[serde(default)]
        speed: Option<f64>,
    },
    /// β's fraction of its interval, 0 to 1.
    Beta {
        /// 0 to 1.
        fraction: f64,
    },
    /// The person's palm acceleration `[ax, ay]`, m/s².
    Palm {
        /// m/s².
        accel: [f64; 2],
    },
    /// A change of the block's spin, rad/s.
    Push {
        /// rad/s.
        theta_dot: f64,
    },
    /// Hold the clock.
    Pause {},
    /// Go on.
    Resume {},
    /// Times real time.
    Speed {
        /// 0.01 to 4.
        speed: f64,
    },
    /// End the run.
    Stop {},
}

impl ClientMessage {
    /// The `type`s, as sent.
    const TYPES: [&str; 8] = [
        "start", "beta", "palm", "push", "pause", "resume", "speed", "stop",
    ];
}

/// A playback speed, checked.
fn checked_speed(speed: f64) -> Result<f64> {
    if !(0.01..=4.0).contains(&speed) {
        return Err(Error::option(
            "speed",
            speed,
            "must be from 0.01 to 4 (times real time)",
        ));
    }
    Ok(speed)
}

fn no_run() -> Error {
    Error::Request(
        "no simulation is running: send {\"type\": \"start\"} first (a run ends with `done`)"
            .into(),
    )
}

/// The plan of a `start`, from the server's cache or made on a blocking thread.
async fn plan_for(
    state: &AppState,
    scenario: &crate::jobs::Scenario,
    duration: Option<f64>,
    factor: Option<f64>,
) -> Result<Arc<crate::jobs::Plan>> {
    let key = json!([scenario, duration, factor]).to_string();
    let cell = {
        let mut plans = state.plans.lock().unwrap_or_else(|e| e.into_inner());
        match plans.iter().find(|(k, _)| *k == key) {
            Some((_, cell)) => cell.clone(),
            None => {
                let cell = super::PlanCell::default();
                plans.push_back((key, cell.clone()));
                while plans.len() > super::KEPT_PLANS {
                    plans.pop_front();
                }
                cell
            }
        }
    };
    let plan = cell
        .get_or_try_init(|| async {
            let s = scenario.clone();
            let cancel = state.cancel.clone();
            let plan = tokio::task::spawn_blocking(move || {
                crate::jobs::plan::plan_only(
                    &s,
                    duration,
                    factor,
                    &crate::jobs::backend_for_plans(crate::jobs::BackendChoice::Auto)?,
                    &cancel,
                )
            })
            .await
            .map_err(|e| Error::Internal(format!("the plan's worker thread failed: {e}")))??;
            Ok::<_, Error>(Arc::new(plan))
        })
        .await?;
    Ok(plan.clone())
}

/// Takes one message; the replies to send.
///
/// Long for a reason: one arm per message type, as the API lists them.
async fn handle(state: &AppState, run: &mut Option<Run>, text: &str) -> Result<Vec<Value>> {
    let message: Value = serde_json::from_str(text).map_err(|e| {
        Error::option(
            "message",
            "the text",
            format!("must be one JSON object ({e})"),
        )
    })?;
    let Value::Object(map) = message else {
        return Err(Error::option(
            "message",
            message.to_string(),
            "must be a JSON object with a \"type\"",
        ));
    };
    const TYPES: &str = "start, beta, palm, push, pause, resume, speed and stop";
    let kind = match map.get("type") {
        Some(Value::String(k)) => k.clone(),
        Some(other) => {
            return Err(Error::Request(format!(
                "a message's \"type\" must be a string, not {}: the types are {TYPES}",
                crate::jobs::cut(&other.to_string(), 40)
            )))
        }
        None => {
            return Err(Error::Request(format!(
                "a message needs a \"type\": the types are {TYPES}"
            )))
        }
    };
    if !ClientMessage::TYPES.contains(&kind.as_str()) {
        return Err(Error::Request(format!(
            "unknown message type `{}`: the types are {TYPES}",
            crate::jobs::cut(&kind, 40)
        )));
    }
    // Externally tagged (`{"beta": {"fraction": …}}`) so that a refusal names its key.
    let mut fields = map;
    fields.remove("type");
    let what = format!("a `{kind}` message");
    let tagged = json!({ kind.as_str(): fields });
    match super::typed::<ClientMessage>(tagged, &what, true)? {
        ClientMessage::Start {
            set,
            duration,
            duration_factor,
            speed,
        } => {
            let set = set.map(Value::Object);
            let scenario = super::scenario_with(&state.scenario, set.as_ref())?.for_robot();
            // A plan may fall back to the DP on the scenario's grid: a client may not ask for
            // one beyond --max-grid (the server's own scenario's grid is its operator's).
            if scenario.grid.size != state.scenario.grid.size {
                state.check_grid(&scenario)?;
            }
            let speed = speed.map(checked_speed).transpose()?.unwrap_or(1.0);
            let plan = plan_for(state, &scenario, duration, duration_factor).await?;
            let live = Live::on_plan(&scenario, plan);
            let replies = vec![plan_message(&live), state_message(&live)];
            *run = Some(Run {
                live,
                speed,
                paused: false,
                last: Instant::now(),
            });
            Ok(replies)
        }
        ClientMessage::Beta { fraction } => {
            let r = run.as_mut().ok_or_else(no_run)?;
            r.live.set_beta(fraction)?;
            Ok(vec![state_message(&r.live)])
        }
        ClientMessage::Palm { accel } => {
            let r = run.as_mut().ok_or_else(no_run)?;
            r.live.set_palm(accel)?;
            Ok(vec![state_message(&r.live)])
        }
        ClientMessage::Push { theta_dot } => {
            let r = run.as_mut().ok_or_else(no_run)?;
            r.live.push(theta_dot)?;
            Ok(vec![state_message(&r.live)])
        }
        ClientMessage::Pause {} | ClientMessage::Resume {} => {
            let r = run.as_mut().ok_or_else(no_run)?;
            r.paused = kind == "pause";
            r.last = Instant::now();
            Ok(vec![state_message(&r.live)])
        }
        ClientMessage::Speed { speed } => {
            let r = run.as_mut().ok_or_else(no_run)?;
            r.speed = checked_speed(speed)?;
            Ok(vec![state_message(&r.live)])
        }
        ClientMessage::Stop {} => {
            let Some(mut r) = run.take() else {
                return Err(no_run());
            };
            let finish = r.live.stop().clone();
            Ok(vec![state_message(&r.live), done_message(&r.live, &finish)])
        }
    }
}
