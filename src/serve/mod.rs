//! `phasedp serve`: the explorer's web page and its HTTP and WebSocket API, on axum and tokio.
//!
//! | endpoint | what |
//! | --- | --- |
//! | `GET /` (`/app.js`, `/style.css`) | the page, embedded in the binary |
//! | `GET /api/health` | `{"ok": true, "version", "simulations", "max_clients"}` |
//! | `POST /api/solve` | `{"command", "set", "grid"}` → the job's summary, `"image"`, `"field"` |
//! | `GET /api/image/{id}.png` | a figure made by `/api/solve` |
//! | WebSocket `/api/sim` | one controllable simulation ([`sim`]) |
//!
//! Every job runs on tokio's blocking threads (at most [`SOLVE_SLOTS`] at once), so a solve
//! never stalls the simulations' streams. Requests carry scenario keys and numbers only, never a
//! path; bodies are bounded by [`MAX_BODY_BYTES`], grids by `--max-grid`, simulations by
//! `--max-clients`. Errors are `{"error": sentence}`, with status 400 for bad input and 500 for
//! the server's own failures.

use crate::error::{Error, Result};
use crate::jobs;
use crate::jobs::Backend;
use crate::jobs::Scenario;
use crate::jobs::SolveOptions;
use crate::progress::CancelFlag;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Path, State, WebSocketUpgrade};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use serde_json::{json, Map, Value};
use std::collections::VecDeque;
use std::future::Future;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::{watch, Semaphore};

pub mod sim;

/// The largest request body, bytes.
pub const MAX_BODY_BYTES: usize = 64 * 1024;
/// The largest WebSocket message from a client, bytes.
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024;
/// Jobs of `/api/solve` that run at once; later ones wait their turn.
pub const SOLVE_SLOTS: usize = 2;
/// Figures kept for `/api/image` (the oldest goes first).
pub const KEPT_IMAGES: usize = 64;
/// Plans kept for `start`.
pub const KEPT_PLANS: usize = 16;
/// The most nodes per axis of the `"field"` a solve returns for the page to draw.
pub const FIELD_NODES: usize = 201;

/// What the server is started with.
pub struct ServeOptions {
    /// The scenario every request starts from (the command line's `--config` and `--set`).
    pub scenario: Scenario,
    /// The largest grid a request may ask for, `[NT, ND]`.
    pub max_grid: [usize; 2],
    /// The most simulations at once.
    pub max_clients: usize,
    /// Where the jobs run.
    pub backend: Backend,
    /// Origins besides the server's own whose pages may call it (`--allow-origin`), e.g.
    /// `http://localhost:3000`.
    pub allow_origins: Vec<String>,
}

impl AppState {
    /// Refuses a scenario whose grid is larger than `--max-grid` (every job a client starts,
    /// HTTP or WebSocket, solves on the scenario's grid, a plan that falls back to the DP
    /// included).
    pub(crate) fn check_grid(&self, scenario: &Scenario) -> Result<()> {
        let [nt, nd] = scenario.grid.size;
        let [mt, md] = self.max_grid;
        if nt > mt || nd > md {
            return Err(Error::option(
                "grid.size",
                format!("[{nt}, {nd}]"),
                format!(
                    "this server takes grids of at most {mt}x{md} nodes (phasedp serve --max-grid)"
                ),
            ));
        }
        Ok(())
    }
}

/// A plan being made, or made, for `start`.
pub(crate) type PlanCell = Arc<tokio::sync::OnceCell<Arc<crate::jobs::Plan>>>;

/// Shared by every request.
pub(crate) struct AppState {
    pub(crate) scenario: Scenario,
    max_grid: [usize; 2],
    pub(crate) max_clients: usize,
    backend: Backend,
    pub(crate) sim_slots: Arc<Semaphore>,
    pub(crate) simulations: AtomicUsize,
    solve_slots: Semaphore,
    images: Mutex<VecDeque<(u64, Bytes)>>,
    next_image: AtomicU64,
    /// The last plans asked for by `start`, by scenario and duration (a restart, or many pages
    /// on one scenario, plan once): a cell per plan, made once on a blocking thread while those
    /// who ask for the same plan wait on its cell; the list's lock is held only to find or add a
    /// cell, never across the work, so plans of other scenarios do not wait.
    pub(crate) plans: std::sync::Mutex<VecDeque<(String, PlanCell)>>,
    pub(crate) shutdown: watch::Receiver<bool>,
    /// Who may call: the `Host` names and `Origin`s the server answers.
    guard: Guard,
    /// Set on shutdown: every running job (solves and plans) stops at its next check.
    pub(crate) cancel: CancelFlag,
}

/// The `Host` and `Origin` a request must carry: the DNS-rebinding and cross-site door shut.
/// A server on a loopback address answers only a `Host` of a loopback name (`localhost`,
/// `127.0.0.1`, `[::1]`) with its port; elsewhere any `Host` with its port. An `Origin`, when a
/// browser sends one, must be `http://` and the request's own `Host` (the page the server
/// serves), or one of `--allow-origin`.
#[derive(Clone, Debug)]
struct Guard {
    port: u16,
    loopback: bool,
    allow_origins: Vec<String>,
}

impl Guard {
    /// Why the request is refused, if it is.
    fn refuse(&self, host: Option<&str>, origin: Option<&str>) -> Option<String> {
        let Some(host) = host else {
            return Some("the request has no Host header".into());
        };
        let (name, port) = match host.rsplit_once(':') {
            Some((n, p)) if !n.is_empty() && !p.contains(']') => (n, p.parse::<u16>().ok()),
            _ => (host, None),
        };
        let port_ok = port.unwrap_or(80) == self.port;
        let name_ok = !self.loopback
            || matches!(
                name.to_ascii_lowercase().as_str(),
                "localhost" | "127.0.0.1" | "[::1]"
            );
        if !(port_ok && name_ok) {
            return Some(format!(
                "this server answers only requests to itself (Host `{}` is not {}:{})",
                crate::jobs::cut(host, 80),
                if self.loopback {
                    "localhost"
                } else {
                    "this machine"
                },
                self.port
            ));
        }
        match origin {
            None => None,
            Some(o) if o == format!("http://{host}") => None,
            Some(o) if self.allow_origins.iter().any(|a| a == o) => None,
            Some(o) => Some(format!(
                "a page from `{}` may not call this server (only its own page at http://{}; phasedp serve --allow-origin ORIGIN lets another)",
                crate::jobs::cut(o, 80),
                crate::jobs::cut(host, 80)
            )),
        }
    }
}

/// Refuses (403, with a sentence) a request whose `Host` or `Origin` [`Guard`] does not let in.
async fn guard(
    State(state): State<Arc<AppState>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let refused = {
        let header = |name: header::HeaderName| {
            request
                .headers()
                .get(name)
                .map(|v| v.to_str().unwrap_or("(not text)"))
        };
        state
            .guard
            .refuse(header(header::HOST), header(header::ORIGIN))
    };
    match refused {
        Some(why) => failure(StatusCode::FORBIDDEN, why),
        None => next.run(request).await,
    }
}

/// Serves on `listener` until `shutdown` completes; then every simulation is closed and the
/// server returns once the last connection has.
pub async fn serve(
    listener: tokio::net::TcpListener,
    options: ServeOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let (stop, stopped) = watch::channel(false);
    let bound = listener.local_addr().map_err(|e| Error::Io {
        action: "read the address of",
        path: "the listening socket".into(),
        source: e,
    })?;
    let guard = Guard {
        port: bound.port(),
        loopback: bound.ip().is_loopback(),
        allow_origins: options.allow_origins,
    };
    let cancel = CancelFlag::new();
    let state = Arc::new(AppState {
        scenario: options.scenario,
        max_grid: options.max_grid,
        max_clients: options.max_clients,
        backend: options.backend,
        sim_slots: Arc::new(Semaphore::new(options.max_clients)),
        simulations: AtomicUsize::new(0),
        solve_slots: Semaphore::new(SOLVE_SLOTS),
        images: Mutex::new(VecDeque::new()),
        next_image: AtomicU64::new(1),
        plans: std::sync::Mutex::new(VecDeque::new()),
        shutdown: stopped,
        guard,
        cancel: cancel.clone(),
    });
    let app = router(state);
    let signal = async move {
        shutdown.await;
        cancel.cancel();
        let _ = stop.send(true);
    };
    // Small frames at 60 Hz: without TCP_NODELAY, Nagle's algorithm and delayed ACKs hold some
    // back for 40 ms.
    use axum::serve::ListenerExt;
    let listener = listener.tap_io(|tcp| {
        let _ = tcp.set_nodelay(true);
    });
    axum::serve(listener, app)
        .with_graceful_shutdown(signal)
        .await
        .map_err(|e| Error::Io {
            action: "serve on",
            path: "the listening socket".into(),
            source: e,
        })
}

fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/", get(|| page(PAGE_HTML, "text/html; charset=utf-8")))
        .route(
            "/app.js",
            get(|| page(PAGE_JS, "text/javascript; charset=utf-8")),
        )
        .route(
            "/style.css",
            get(|| page(PAGE_CSS, "text/css; charset=utf-8")),
        )
        .route("/api/health", get(health))
        .route("/api/solve", post(solve))
        .route("/api/image/{file}", get(image))
        .route("/api/sim", get(sim_upgrade))
        .fallback(|| async { failure(StatusCode::NOT_FOUND, "no such page or endpoint") })
        .method_not_allowed_fallback(|| async {
            failure(
                StatusCode::METHOD_NOT_ALLOWED,
                "this endpoint does not take that method (the API: GET /api/health, POST /api/solve, GET /api/image/ID.png, WebSocket /api/sim)",
            )
        })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

const PAGE_HTML: &str = include_str!("page/index.html");
const PAGE_JS: &str = include_str!("page/app.js");
const PAGE_CSS: &str = include_str!("page/style.css");

async fn page(body: &'static str, kind: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

/// `{"error": sentence}` with `status`.
fn failure(status: StatusCode, sentence: impl Into<String>) -> Response {
    (status, axum::Json(json!({ "error": sentence.into() }))).into_response()
}

fn error_response(e: &Error) -> Response {
    let status = if e.is_invalid_input() || matches!(e, Error::Unreachable(_)) {
        StatusCode::BAD_REQUEST
    } else {
        StatusCode::INTERNAL_SERVER_ERROR
    };
    failure(status, e.to_string())
}

async fn health(State(state): State<Arc<AppState>>) -> Response {
    axum::Json(json!({
        "ok": true,
        "version": env!("CARGO_PKG_VERSION"),
        "simulations": state.simulations.load(Ordering::SeqCst),
        "max_clients": state.max_clients,
        "max_grid": state.max_grid,
    }))
    .into_response()
}

/// The scenario of a request: the server's, with `set` (scenario keys to numbers or arrays of
/// numbers) applied and validated.
pub(crate) fn scenario_with(base: &Scenario, set: Option<&Value>) -> Result<Scenario> {
    let mut scenario = base.clone();
    match set {
        None | Some(Value::Null) => {}
        Some(Value::Object(map)) => {
            for (key, value) in map {
                scenario.set(key, &toml_value(key, value)?)?;
            }
        }
        Some(other) => {
            return Err(Error::option(
                "set",
                other.to_string(),
                "must be an object of scenario keys, e.g. {\"contact.friction\": 1.3}",
            ))
        }
    }
    scenario.validate()?;
    Ok(scenario)
}

fn toml_value(key: &str, value: &Value) -> Result<toml::Value> {
    let wrong = || {
        Error::invalid(
            key,
            value.to_string(),
            "the value must be a number or an array of numbers, e.g. 1.3 or [2048, 2048]",
        )
    };
    match value {
        Value::Number(n) => match n.as_i64() {
            Some(i) => Ok(toml::Value::Integer(i)),
            None => n.as_f64().map(toml::Value::Float).ok_or_else(wrong),
        },
        Value::Array(items) => items
            .iter()
            .map(|v| match v {
                Value::Number(_) => toml_value(key, v),
                _ => Err(wrong()),
            })
            .collect::<Result<Vec<_>>>()
            .map(toml::Value::Array),
        _ => Err(wrong()),
    }
}

/// Reads a JSON object from a request body, or says in one sentence why not.
fn json_object(body: &[u8], what: &str) -> Result<Map<String, Value>> {
    let value: Value = serde_json::from_slice(body).map_err(|e| {
        Error::Request(format!(
            "{what} must be one JSON object, e.g. {{\"command\": \"solve\", \"grid\": [513, 513]}}; this body is not JSON ({e})"
        ))
    })?;
    match value {
        Value::Object(map) => Ok(map),
        other => Err(Error::Request(format!(
            "{what} must be a JSON object, not {other}"
        ))),
    }
}

/// The body of `/api/solve`, typed: unknown keys are refused (`{"out": …}` is no key of it).
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SolveBody {
    /// The job, `solve` where not given.
    #[serde(default)]
    command: Command,
    /// Scenario keys and values, as `--set` takes them.
    #[serde(default)]
    set: Option<Map<String, Value>>,
    /// `[NT, ND]`, the same as `set: {"grid.size": …}`.
    #[serde(default)]
    grid: Option<[u32; 2]>,
}

/// The jobs `/api/solve` runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
enum Command {
    /// The cost-to-go.
    #[default]
    Solve,
    /// The cone field.
    Cone,
    /// The reachable sets.
    Reach,
}

/// `value` as `T`, or one sentence naming the key that did not fit (`{what}: `grid[1]`:
/// invalid value: …`). With `tagged`, `value` is `{variant: fields}` and the path is told from
/// the fields (`beta.fraction` is `fraction` to a sender who wrote the variant as "type").
pub(crate) fn typed<T: serde::de::DeserializeOwned>(
    value: Value,
    what: &str,
    tagged: bool,
) -> Result<T> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let path = match e.path().iter().next() {
            Some(serde_path_to_error::Segment::Map { key }) if tagged => {
                path.get(key.len() + 1..).unwrap_or(".").to_string()
            }
            _ => path,
        };
        let path = if path.is_empty() {
            ".".to_string()
        } else {
            path
        };
        let inner = crate::jobs::cut(&e.inner().to_string(), 200);
        Error::Request(if path == "." {
            format!("{what}: {inner}")
        } else {
            format!("{what}: `{path}`: {inner}")
        })
    })
}

/// What `/api/solve` asked for.
struct SolveRequest {
    command: Command,
    scenario: Scenario,
}

impl SolveRequest {
    fn parse(state: &AppState, body: &[u8]) -> Result<SolveRequest> {
        let map = json_object(body, "a request")?;
        let body: SolveBody = typed(
            Value::Object(map),
            "the request (keys command, set, grid)",
            false,
        )?;
        let mut set = body.set.unwrap_or_default();
        if let Some(grid) = body.grid {
            set.insert("grid.size".into(), json!(grid));
        }
        let scenario = scenario_with(&state.scenario, Some(&Value::Object(set)))?;
        state.check_grid(&scenario)?;
        Ok(SolveRequest {
            command: body.command,
            scenario,
        })
    }
}

async fn solve(
    State(state): State<Arc<AppState>>,
    body: std::result::Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Response {
    let body = match body {
        Ok(b) => b,
        Err(e) => {
            return failure(
                StatusCode::BAD_REQUEST,
                format!("the request body could not be read: {e} (at most {MAX_BODY_BYTES} bytes)"),
            )
        }
    };
    let request = match SolveRequest::parse(&state, &body) {
        Ok(r) => r,
        Err(e) => return error_response(&e),
    };
    let Ok(_slot) = state.solve_slots.acquire().await else {
        return failure(
            StatusCode::INTERNAL_SERVER_ERROR,
            "the server is shutting down",
        );
    };
    let worker = state.clone();
    let done = tokio::task::spawn_blocking(move || run_job(&worker, &request)).await;
    match done {
        Ok(Ok((mut summary, png))) => {
            let id = state.next_image.fetch_add(1, Ordering::SeqCst);
            {
                let mut images = state.images.lock().expect("image store");
                images.push_back((id, Bytes::from(png)));
                while images.len() > KEPT_IMAGES {
                    images.pop_front();
                }
            }
            summary.insert("image".into(), json!(format!("/api/image/{id}.png")));
            axum::Json(Value::Object(summary)).into_response()
        }
        Ok(Err(e)) => error_response(&e),
        Err(e) => failure(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("the job failed: {e}"),
        ),
    }
}

/// Runs the job: its summary with a `"field"` for the page, and its figure.
fn run_job(state: &AppState, request: &SolveRequest) -> Result<(Map<String, Value>, Vec<u8>)> {
    let options = SolveOptions::default();
    let scenario = &request.scenario;
    let (summary, png, field) = match request.command {
        Command::Cone => {
            let r = jobs::cone::cone(scenario, &state.backend, &state.cancel)?;
            let f = &r.field;
            let field = field_json(r.grid(), &[("lower", &f.lower), ("upper", &f.upper)]);
            (r.summary(), r.figure()?, field)
        }
        Command::Reach => {
            let r = jobs::reach::reach(
                scenario,
                &options,
                jobs::reach::Budget::default(),
                &state.backend,
                &state.cancel,
            )?;
            let funnel: Vec<f32> = (0..r.grid().len())
                .map(|k| if r.in_funnel(k) { 1.0 } else { 0.0 })
                .collect();
            let field = field_json(
                r.grid(),
                &[
                    ("time_to_go", &r.reach.time_to_go),
                    ("time_to_come", &r.reach.time_to_come),
                    ("funnel", &funnel),
                ],
            );
            (r.summary(), r.figure()?, field)
        }
        Command::Solve => {
            let r = jobs::solve::solve(scenario, &options, &state.backend, &state.cancel)?;
            let field = field_json(r.grid(), &[("value", r.value_column_major())]);
            (r.summary(), r.figure()?, field)
        }
    };
    let mut summary = match summary {
        Value::Object(map) => map,
        other => Map::from_iter([("summary".to_string(), other)]),
    };
    summary.insert("field".into(), field);
    Ok((summary, png))
}

/// Column-major fields (node `(i, j)` at `i · ND + j`) at most [`FIELD_NODES`] per axis, as
/// `{"theta": [lo, hi], "theta_dot": [lo, hi], "size": [nt, nd], name: row-major values
/// (θ̇ rows from the lowest, θ along a row; null where not finite)}`.
fn field_json(grid: &crate::jobs::Grid, layers: &[(&str, &[f32])]) -> Value {
    let pick = |n: usize| -> Vec<usize> {
        let m = n.min(FIELD_NODES);
        (0..m)
            .map(|k| {
                if m == 1 {
                    0
                } else {
                    (k * (n - 1) + (m - 1) / 2) / (m - 1)
                }
            })
            .collect()
    };
    let (is, js) = (pick(grid.nt()), pick(grid.nd()));
    let nd = grid.nd();
    let mut out = Map::new();
    out.insert(
        "theta".into(),
        json!([
            grid.theta.coord(is[0]),
            grid.theta.coord(*is.last().unwrap_or(&0))
        ]),
    );
    out.insert(
        "theta_dot".into(),
        json!([
            grid.theta_dot.coord(js[0]),
            grid.theta_dot.coord(*js.last().unwrap_or(&0))
        ]),
    );
    out.insert("size".into(), json!([is.len(), js.len()]));
    for (name, values) in layers {
        let row_major: Vec<Value> = js
            .iter()
            .flat_map(|&j| is.iter().map(move |&i| (i, j)))
            .map(|(i, j)| {
                let v = values[i * nd + j];
                if v.is_finite() {
                    json!(v)
                } else {
                    Value::Null
                }
            })
            .collect();
        out.insert((*name).into(), Value::Array(row_major));
    }
    Value::Object(out)
}

async fn image(State(state): State<Arc<AppState>>, Path(file): Path<String>) -> Response {
    let id = file
        .strip_suffix(".png")
        .and_then(|n| n.parse::<u64>().ok());
    let found = id.and_then(|id| {
        let images = state.images.lock().expect("image store");
        images
            .iter()
            .find(|(k, _)| *k == id)
            .map(|(_, b)| b.clone())
    });
    match found {
        Some(png) => ([(header::CONTENT_TYPE, "image/png")], png).into_response(),
        None => failure(
            StatusCode::NOT_FOUND,
            format!(
                "no figure `{}` here (the server keeps the last {KEPT_IMAGES})",
                crate::jobs::cut(&file, 40)
            ),
        ),
    }
}

async fn sim_upgrade(State(state): State<Arc<AppState>>, ws: WebSocketUpgrade) -> Response {
    // The protocol takes up to four times the limit, so that a message over it is answered with
    // a close frame that says why (1009) rather than a dropped connection.
    ws.max_message_size(4 * MAX_MESSAGE_BYTES)
        .max_frame_size(4 * MAX_MESSAGE_BYTES)
        .on_upgrade(move |socket| sim::session(socket, state))
}
