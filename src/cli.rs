//! The command line: argument parsing and one function per command. `main` only calls [`run`].

use crate::backend::{Backend, BackendChoice};
use crate::cone::ConeField;
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::model::TippingModel;
use crate::output::Staged;
use crate::scenario::Scenario;
use crate::{npy, plot};
use clap::{Args, Parser, Subcommand};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::Instant;

/// Time-optimal planning and reachability for dynamic block tipping in the (θ, θ̇) plane.
#[derive(Debug, Parser)]
#[command(name = "phasedp", version, about, long_about = None)]
pub struct Cli {
    /// What to compute (default: `solve`... until it lands, `cone`).
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Options every command takes.
    #[command(flatten)]
    pub common: Common,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The feasible tangent cone [L, U] of θ̈ at every grid node: lower.npy, upper.npy,
    /// feasible.npy, cone.png, summary.json.
    Cone,
}

/// Options every command takes.
#[derive(Debug, Args)]
pub struct Common {
    /// Scenario file (TOML); every key optional, defaults are the canonical scenario.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one scenario key, e.g. --set contact.friction=1.3 (repeatable).
    #[arg(long = "set", global = true, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Grid size NTxND (nodes along θ, along θ̇): shorthand for --set grid.size=[NT,ND].
    #[arg(long, global = true, value_name = "NTxND")]
    pub grid: Option<String>,
    /// auto: a hardware GPU if found, else the CPU; gpu: any wgpu adapter (software counts); cpu.
    #[arg(long, global = true, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Output directory (created if missing).
    #[arg(long, global = true, default_value = "out", value_name = "DIR")]
    pub out: PathBuf,
    /// No progress bars or tables on the terminal.
    #[arg(long, global = true)]
    pub quiet: bool,
}

impl Common {
    /// The scenario: canonical defaults, then `--config`, then `--set`, then `--grid`, validated.
    pub fn scenario(&self) -> Result<Scenario> {
        let mut overrides = self.set.clone();
        if let Some(text) = &self.grid {
            let [nt, nd] = parse_grid(text)?;
            overrides.push(format!("grid.size=[{nt}, {nd}]"));
        }
        Scenario::load(self.config.as_deref(), &overrides)
    }
}

/// Parses `NTxND`.
pub fn parse_grid(text: &str) -> Result<[usize; 2]> {
    let bad = || Error::InvalidOption {
        option: "--grid".into(),
        value: format!("`{text}`"),
        allowed: "write NTxND with two whole numbers >= 2, e.g. --grid 1024x1024".into(),
    };
    let (a, b) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let parse = |s: &str| s.trim().parse::<usize>().map_err(|_| bad());
    Ok([parse(a)?, parse(b)?])
}

/// Runs one invocation.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Cone) | None => cone(&cli.common),
    }
}

/// Keys every summary.json has; command-specific keys are added by the caller.
pub fn summary(
    command: &str,
    scenario: &Scenario,
    grid: &Grid,
    backend: &Backend,
    timings: &[(&str, f64)],
) -> serde_json::Map<String, Value> {
    let mut map = serde_json::Map::new();
    map.insert("command".into(), json!(command));
    map.insert("version".into(), json!(env!("CARGO_PKG_VERSION")));
    map.insert("scenario".into(), json!(scenario));
    map.insert("grid".into(), grid.summary());
    map.insert("backend".into(), json!(backend.info()));
    let timings: serde_json::Map<String, Value> = timings
        .iter()
        .map(|(k, v)| (k.to_string(), json!(v)))
        .collect();
    map.insert("timings_s".into(), Value::Object(timings));
    map
}

/// Writes an `(ND, NT)` field as `.npy`.
pub fn write_field<T: npy::NpyElement>(
    out: &mut Staged,
    name: &str,
    grid: &Grid,
    data: &[T],
) -> Result<()> {
    out.write(name, |w| npy::write(w, &[grid.nd(), grid.nt()], data))
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// `phasedp cone`.
pub fn cone(common: &Common) -> Result<()> {
    let total = Instant::now();
    let scenario = common.scenario()?;
    let model = TippingModel::new(&scenario);
    let grid = Grid::new(&scenario);
    let backend = Backend::open(common.backend)?;
    let say = |line: String| {
        if !common.quiet {
            eprintln!("{line}");
        }
    };
    let info = backend.info();
    say(format!(
        "phasedp cone: grid {}x{} on {}{}",
        grid.nt(),
        grid.nd(),
        info.kind,
        info.adapter
            .as_ref()
            .map(|a| format!(" ({a})"))
            .unwrap_or_default()
    ));

    let t = Instant::now();
    let field = backend.cone_field(&model, &grid)?;
    let t_cone = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let png = plot::cone::render(&field, &scenario)?;
    let t_render = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut out = Staged::new(&common.out)?;
    write_field(&mut out, "lower.npy", &grid, &field.lower)?;
    write_field(&mut out, "upper.npy", &grid, &field.upper)?;
    write_field(&mut out, "feasible.npy", &grid, &field.feasible)?;
    out.write_bytes("cone.png", &png)?;
    let t_write = t.elapsed().as_secs_f64();

    let mut map = summary(
        "cone",
        &scenario,
        &grid,
        &backend,
        &[
            ("cone", t_cone),
            ("render", t_render),
            ("write", t_write),
            ("total", total.elapsed().as_secs_f64()),
        ],
    );
    let [s_theta, s_theta_dot] = scenario.start.state;
    let exact = model.bounds(s_theta, s_theta_dot);
    map.insert("feasible_fraction".into(), json!(field.feasible_fraction()));
    map.insert(
        "lower_at_start".into(),
        exact.map_or(Value::Null, |b| json!(b.lower)),
    );
    map.insert(
        "upper_at_start".into(),
        exact.map_or(Value::Null, |b| json!(b.upper)),
    );
    map.insert(
        "start_node".into(),
        node_summary(&field, scenario.start.state),
    );
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    let files = out.commit()?;

    say(format!(
        "feasible fraction {:.4}; at the start L = {}, U = {} rad/s²",
        field.feasible_fraction(),
        exact.map_or("-".into(), |b| format!("{:.4}", b.lower)),
        exact.map_or("-".into(), |b| format!("{:.4}", b.upper)),
    ));
    say(format!(
        "cone {t_cone:.3} s, render {t_render:.3} s, write {t_write:.3} s; wrote {} files to {}",
        files.len(),
        common.out.display()
    ));
    Ok(())
}

/// The field at the node nearest a state: what the `.npy` files hold there.
fn node_summary(field: &ConeField, state: [f64; 2]) -> Value {
    let grid = &field.grid;
    let (i, j) = grid.nearest(state);
    let k = grid.index(i, j);
    json!({
        "index": [i, j],
        "theta": grid.theta.coord(i),
        "theta_dot": grid.theta_dot.coord(j),
        "feasible": field.feasible[k] != 0,
        "lower": finite_or_null(field.lower[k] as f64),
        "upper": finite_or_null(field.upper[k] as f64),
    })
}
