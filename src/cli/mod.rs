//! The command line: argument parsing and one function per command. `main` only calls [`run`].

use crate::backend::{Backend, BackendChoice};
use crate::cone::ConeField;
use crate::dp::{Method, Problem, SolveOptions};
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

pub mod plan;
pub use plan::{AnimateArgs, PlanArgs};

/// Time-optimal planning and reachability for dynamic block tipping in the (θ, θ̇) plane.
#[derive(Debug, Parser)]
#[command(name = "phasedp", version, about, long_about = None)]
pub struct Cli {
    /// What to compute (default: `solve`).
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
    /// The time-optimal cost-to-go and feedback controller by Bellman backups: cost_to_go.npy,
    /// policy.npy, trajectory.csv, cost_to_go.png, summary.json. The default command.
    Solve(SolveArgs),
    /// Reachability: time-to-go, time-to-come, the reachable sets and the funnel of trajectories
    /// within a time budget: time_to_go.npy, time_to_come.npy, funnel.npy, reach.png, summary.json.
    Reach(ReachArgs),
    /// Sweep one or two scenario keys over ranges, a solve per point: sweep.csv, sweep.png,
    /// summary.json. `--shard I/N` runs every N-th point from I; `--merge DIR...` joins shards.
    Sweep(SweepArgs),
    /// Phase-plane plan: forward U and backward L curves with a switch (or a fixed duration),
    /// the nullspace family of palm motions, an independent physics check of each: plan.csv,
    /// palm_family.csv, plan.png, palm_family.png, summary.json.
    Plan(PlanArgs),
    /// A GIF of the palm and block moving for a plan, a few family members side by side:
    /// plan.gif, summary.json.
    Animate(AnimateArgs),
}

/// Options of `sweep`.
#[derive(Debug, Args, Clone)]
pub struct SweepArgs {
    /// KEY=START:STOP:COUNT (once or twice), e.g. --vary contact.friction=1.2:2.0:17 or
    /// --vary palm.max_accel.0=8:24:9.
    #[arg(long, value_name = "KEY=START:STOP:N")]
    pub vary: Vec<String>,
    /// Run only the points whose index is I modulo N (0 <= I < N), for job arrays.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Join the sweep.csv files of these shard directories into one table and plot in --out.
    #[arg(long, value_name = "DIR", num_args = 1..)]
    pub merge: Vec<PathBuf>,
    /// Solver options.
    #[command(flatten)]
    pub solve: SolveArgs,
}

/// Options of `reach`.
#[derive(Debug, Args, Clone)]
pub struct ReachArgs {
    /// The funnel's time budget T in seconds: states on some start-to-goal trajectory taking at
    /// most T.
    #[arg(long, value_name = "SECONDS", conflicts_with = "budget_factor")]
    pub budget: Option<f64>,
    /// The budget as a multiple of the optimum T* (default 1.25).
    #[arg(long, value_name = "K")]
    pub budget_factor: Option<f64>,
    /// Solver options.
    #[command(flatten)]
    pub solve: SolveArgs,
}

/// Options of `solve`.
#[derive(Debug, Args, Clone)]
pub struct SolveArgs {
    /// march: θ as the stage variable, a few passes (fast, the default); value-iteration: the
    /// paper's fixed-dt Jacobi sweeps (the slow reference).
    #[arg(long, value_enum, default_value_t = Method::March)]
    pub method: Method,
    /// Value iteration's time step in seconds (default: the step that moves the fastest state by
    /// 2·sqrt(NT) cells of θ).
    #[arg(long, value_name = "SECONDS")]
    pub dt: Option<f64>,
    /// Converged when no value changes by more than this in a pass (seconds).
    #[arg(long, default_value_t = 1e-7, value_name = "SECONDS")]
    pub tolerance: f64,
    /// Stop after this many passes even if not converged (default: 50 for the march, 100000
    /// sweeps for value iteration).
    #[arg(long, value_name = "N")]
    pub max_passes: Option<u32>,
}

impl Default for SolveArgs {
    fn default() -> Self {
        SolveArgs {
            method: Method::March,
            dt: None,
            tolerance: 1e-7,
            max_passes: None,
        }
    }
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
        Some(Command::Cone) => cone(&cli.common),
        Some(Command::Solve(args)) => solve(&cli.common, &args),
        Some(Command::Reach(args)) => reach(&cli.common, &args),
        Some(Command::Sweep(args)) => sweep(&cli.common, &args),
        Some(Command::Plan(args)) => plan::plan(&cli.common, &args),
        Some(Command::Animate(args)) => plan::animate(&cli.common, &args),
        None => solve(&cli.common, &SolveArgs::default()),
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

/// Writes an `(ND, NT)` field given node by node, `at(i, j)`, in bands of 64 rows (no full copy
/// in memory). Within a band `at` is called column by column, so a column-major source is read
/// contiguously.
pub fn write_field_with<T: npy::NpyElement + Default>(
    out: &mut Staged,
    name: &str,
    grid: &Grid,
    at: impl Fn(usize, usize) -> T,
) -> Result<()> {
    const BAND: usize = 64;
    let (nt, nd) = (grid.nt(), grid.nd());
    out.write(name, |w| {
        use std::io::Write;
        w.write_all(&npy::header::<T>(&[nd, nt]))?;
        let mut band = vec![T::default(); BAND * nt];
        for j0 in (0..nd).step_by(BAND) {
            let rows = BAND.min(nd - j0);
            for i in 0..nt {
                for r in 0..rows {
                    band[r * nt + i] = at(i, j0 + r);
                }
            }
            w.write_all(bytemuck::cast_slice(&band[..rows * nt]))?;
        }
        Ok(())
    })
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

impl SolveArgs {
    /// The solver options, checked.
    pub fn options(&self, grid: &Grid) -> Result<SolveOptions> {
        let bad = |option: &str, value: String, allowed: &str| Error::InvalidOption {
            option: option.into(),
            value,
            allowed: allowed.into(),
        };
        if let Some(dt) = self.dt {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(bad(
                    "--dt",
                    dt.to_string(),
                    "must be a positive number of seconds",
                ));
            }
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(bad(
                "--tolerance",
                self.tolerance.to_string(),
                "must be a positive number of seconds",
            ));
        }
        if self.max_passes == Some(0) {
            return Err(bad("--max-passes", "0".into(), "must be at least 1"));
        }
        let default_passes = match self.method {
            Method::March => 50,
            Method::ValueIteration => 100_000,
        };
        Ok(SolveOptions {
            method: self.method,
            tolerance: self.tolerance as f32,
            max_passes: self.max_passes.unwrap_or(default_passes),
            dt: Some(
                self.dt
                    .map_or_else(|| crate::dp::default_dt(grid), |d| d as f32),
            ),
            threads: None,
        })
    }
}

/// A progress bar that appears only once a run has taken a second.
struct Progress {
    start: Instant,
    quiet: bool,
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(quiet: bool) -> Self {
        Progress {
            start: Instant::now(),
            quiet,
            bar: None,
        }
    }

    fn pass(&mut self, passes: u32, residual: f32) {
        if self.quiet || self.start.elapsed().as_secs_f64() < 1.0 {
            return;
        }
        let bar = self.bar.get_or_insert_with(|| {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.set_style(
                indicatif::ProgressStyle::with_template("{spinner} solving [{elapsed}] {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
            bar
        });
        bar.set_message(format!("pass {passes}, residual {residual:.3e} s"));
        bar.tick();
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

/// What `solve` and `reach` set up before they solve: the scenario, the backend, the cone field
/// turned into a problem.
struct Prepared {
    scenario: Scenario,
    grid: Grid,
    options: SolveOptions,
    backend: Backend,
    problem: Problem,
    feasible: Vec<u8>,
    t_cone: f64,
}

fn prepare(common: &Common, args: &SolveArgs, command: &str, fields: usize) -> Result<Prepared> {
    let scenario = common.scenario()?;
    let model = TippingModel::new(&scenario);
    let grid = Grid::new(&scenario);
    let options = args.options(&grid)?;
    let [s_theta, s_theta_dot] = scenario.start.state;
    if model.bounds(s_theta, s_theta_dot).is_none() {
        return Err(Error::invalid(
            "start.state",
            format!("[{s_theta}, {s_theta_dot}]"),
            "rolling contact cannot be kept there (the start must be a feasible state)",
        ));
    }
    crate::cone::check_host_memory(
        &grid,
        crate::cone::HOST_BYTES_PER_NODE + fields * crate::dp::SOLVE_BYTES_PER_NODE,
        &format!("phasedp {command}"),
    )?;
    let backend = Backend::open(common.backend)?;
    if !common.quiet {
        let info = backend.info();
        eprintln!(
            "phasedp {command}: grid {}x{}, {:?} on {}{}",
            grid.nt(),
            grid.nd(),
            options.method,
            info.kind,
            info.adapter
                .as_ref()
                .map(|a| format!(" ({a})"))
                .unwrap_or_default()
        );
    }
    let t = Instant::now();
    let field = backend.cone_field(&model, &grid)?;
    let t_cone = t.elapsed().as_secs_f64();
    let (mut problem, feasible) = Problem::tipping_owned(&scenario, &model, field)?;
    problem.dp.dt = options.dt.unwrap_or(0.0);
    Ok(Prepared {
        scenario,
        grid,
        options,
        backend,
        problem,
        feasible,
        t_cone,
    })
}

/// `phasedp solve` (and `phasedp` with no command).
pub fn solve(common: &Common, args: &SolveArgs) -> Result<()> {
    let total = Instant::now();
    let Prepared {
        scenario,
        grid,
        options,
        backend,
        problem,
        feasible,
        t_cone,
    } = prepare(common, args, "solve", 1)?;
    let [s_theta, s_theta_dot] = scenario.start.state;
    let say = |line: String| {
        if !common.quiet {
            eprintln!("{line}");
        }
    };
    let info = backend.info();

    let t = Instant::now();
    let mut progress = Progress::new(common.quiet);
    let solution = backend.solve(&problem, &options, |p, r| progress.pass(p, r))?;
    progress.finish();
    let t_solve = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let start = crate::rollout::choice(&problem, &solution, s_theta as f32, s_theta_dot as f32);
    let start_cost = start.map(|c| c.cost).filter(|c| c.is_finite());
    let rollout = crate::rollout::rollout_solution(&problem, &solution, scenario.start.state);
    let t_rollout = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let subtitle = format!(
        "{} on {}x{} ({}): V(start) = {}, {} pass{}",
        match options.method {
            Method::March => "march",
            Method::ValueIteration => "value iteration",
        },
        grid.nt(),
        grid.nd(),
        info.kind,
        start_cost.map_or("unreachable".to_string(), |c| format!("{:.2} ms", c * 1e3)),
        solution.passes,
        if solution.passes == 1 { "" } else { "es" }
    );
    let png = plot::cost_to_go::render(&plot::cost_to_go::CostToGoFigure {
        grid: &grid,
        value: &solution.value,
        feasible: &feasible,
        rollout: &rollout,
        scenario: &scenario,
        subtitle,
    })?;
    let t_render = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut out = Staged::new(&common.out)?;
    let nd = grid.nd();
    write_field_with(&mut out, "cost_to_go.npy", &grid, |i, j| {
        solution.value[i * nd + j]
    })?;
    write_field_with(&mut out, "policy.npy", &grid, |i, j| {
        solution.theta_ddot(&problem, i * nd + j)
    })?;
    out.write("trajectory.csv", |w| {
        use std::io::Write;
        writeln!(w, "t,theta,theta_dot,theta_ddot")?;
        for p in &rollout.samples {
            writeln!(w, "{},{},{},{}", p.t, p.theta, p.theta_dot, p.theta_ddot)?;
        }
        Ok(())
    })?;
    out.write_bytes("cost_to_go.png", &png)?;
    let t_write = t.elapsed().as_secs_f64();

    let mut map = summary(
        "solve",
        &scenario,
        &grid,
        &backend,
        &[
            ("cone", t_cone),
            ("solve", t_solve),
            ("rollout", t_rollout),
            ("render", t_render),
            ("write", t_write),
            ("total", total.elapsed().as_secs_f64()),
        ],
    );
    map.insert(
        "start_cost_s".into(),
        start_cost.map_or(Value::Null, |c| json!(c)),
    );
    map.insert(
        "solve".into(),
        json!({
            "method": options.method,
            "passes": solution.passes,
            "residual_s": finite_or_null(solution.residual as f64),
            "converged": solution.converged,
            "tolerance_s": options.tolerance,
            "dt_s": if options.method == Method::ValueIteration { json!(problem.dp.dt) } else { Value::Null },
            "bytes_per_node": crate::cone::HOST_BYTES_PER_NODE + crate::dp::SOLVE_BYTES_PER_NODE,
        }),
    );
    map.insert(
        "rollout".into(),
        json!({"duration_s": rollout.duration(), "reached_goal": rollout.reached_goal, "samples": rollout.samples.len()}),
    );
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    out.commit()?;

    match start_cost {
        Some(c) => say(format!(
            "V(start) = {:.3} ms; rollout {:.3} ms, {}",
            c * 1e3,
            rollout.duration() * 1e3,
            if rollout.reached_goal { "reached the goal" } else { "did NOT reach the goal" }
        )),
        None => say("the goal cannot be reached from the start while keeping rolling contact (start_cost_s: null)".into()),
    }
    say(format!(
        "cone {t_cone:.3} s, solve {t_solve:.3} s ({} passes, residual {:.2e} s{}), render {t_render:.3} s; wrote 5 files to {}",
        solution.passes,
        solution.residual,
        if solution.converged { "" } else { ", NOT converged" },
        common.out.display()
    ));
    Ok(())
}

/// `phasedp reach`.
pub fn reach(common: &Common, args: &ReachArgs) -> Result<()> {
    let total = Instant::now();
    let bad = |option: &str, value: f64| Error::InvalidOption {
        option: option.into(),
        value: value.to_string(),
        allowed: "must be a positive, finite number".into(),
    };
    if let Some(b) = args.budget.filter(|b| !(b.is_finite() && *b > 0.0)) {
        return Err(bad("--budget", b));
    }
    if let Some(k) = args.budget_factor.filter(|k| !(k.is_finite() && *k > 0.0)) {
        return Err(bad("--budget-factor", k));
    }
    let Prepared {
        scenario,
        grid,
        options,
        backend,
        problem,
        feasible,
        t_cone,
    } = prepare(common, &args.solve, "reach", 2)?;
    // Checked before solving: time-to-come needs the start on the first column.
    problem.time_to_come(scenario.start.state)?;
    let say = |line: String| {
        if !common.quiet {
            eprintln!("{line}");
        }
    };
    let t = Instant::now();
    let mut progress = Progress::new(common.quiet);
    let reach = crate::reach::Reach::solve(
        &backend,
        &problem,
        scenario.start.state,
        &options,
        |p, r| progress.pass(p, r),
    )?;
    progress.finish();
    let t_solve = t.elapsed().as_secs_f64();

    let [s_theta, s_theta_dot] = scenario.start.state;
    let t_star = crate::rollout::choice(&problem, &reach.go, s_theta as f32, s_theta_dot as f32)
        .map(|c| c.cost as f64)
        .filter(|c| c.is_finite());
    let rollout = crate::rollout::rollout_solution(&problem, &reach.go, scenario.start.state);
    let (budget, factor) = match (args.budget, t_star) {
        (Some(b), t) => (b, t.map(|t| b / t)),
        (None, Some(t)) => {
            let k = args.budget_factor.unwrap_or(1.25);
            (k * t, Some(k))
        }
        (None, None) => (0.0, None),
    };
    let areas = reach.areas(&feasible, budget);

    let t = Instant::now();
    let subtitle = format!(
        "{}x{}: T* = {}, budget {:.2} ms{}; funnel {:.2}% of the feasible area",
        grid.nt(),
        grid.nd(),
        t_star.map_or("unreachable".into(), |t| format!("{:.2} ms", t * 1e3)),
        budget * 1e3,
        factor.map_or(String::new(), |k| format!(" ({k:.3} T*)")),
        areas.funnel.fraction_of_feasible * 100.0
    );
    let png = plot::reach::render(&plot::reach::ReachFigure {
        reach: &reach,
        feasible: &feasible,
        rollout: &rollout,
        scenario: &scenario,
        budget,
        subtitle,
    })?;
    let t_render = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut out = Staged::new(&common.out)?;
    let nd = grid.nd();
    write_field_with(&mut out, "time_to_go.npy", &grid, |i, j| {
        reach.time_to_go[i * nd + j]
    })?;
    write_field_with(&mut out, "time_to_come.npy", &grid, |i, j| {
        reach.time_to_come[i * nd + j]
    })?;
    write_field_with(&mut out, "funnel.npy", &grid, |i, j| {
        reach.in_funnel(i * nd + j, budget) as u8
    })?;
    out.write_bytes("reach.png", &png)?;
    let t_write = t.elapsed().as_secs_f64();

    let mut map = summary(
        "reach",
        &scenario,
        &grid,
        &backend,
        &[
            ("cone", t_cone),
            ("solve", t_solve),
            ("render", t_render),
            ("write", t_write),
            ("total", total.elapsed().as_secs_f64()),
        ],
    );
    map.insert("t_star_s".into(), t_star.map_or(Value::Null, |t| json!(t)));
    map.insert(
        "start_cost_s".into(),
        t_star.map_or(Value::Null, |t| json!(t)),
    );
    map.insert("budget_s".into(), json!(budget));
    map.insert(
        "budget_factor".into(),
        factor.map_or(Value::Null, |k| json!(k)),
    );
    map.insert("funnel_empty".into(), json!(areas.funnel.nodes == 0));
    map.insert("areas".into(), json!(areas));
    map.insert(
        "solve".into(),
        json!({
            "method": options.method,
            "passes": [reach.go.passes, reach.come.passes],
            "residual_s": [finite_or_null(reach.go.residual as f64), finite_or_null(reach.come.residual as f64)],
            "converged": reach.go.converged && reach.come.converged,
        }),
    );
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    out.commit()?;

    match t_star {
        Some(t) if areas.funnel.nodes == 0 => say(format!(
            "T* = {:.3} ms; the budget {:.3} ms is below what the grid can do: the funnel is empty",
            t * 1e3,
            budget * 1e3
        )),
        Some(t) => say(format!(
            "T* = {:.3} ms; funnel within {:.3} ms: {:.4} rad²/s, {:.2}% of the feasible area",
            t * 1e3,
            budget * 1e3,
            areas.funnel.area,
            areas.funnel.fraction_of_feasible * 100.0
        )),
        None => say("the goal cannot be reached from the start: no funnel (t_star_s: null)".into()),
    }
    say(format!(
        "cone {t_cone:.3} s, solve {t_solve:.3} s (both fields), render {t_render:.3} s; wrote 5 files to {}",
        common.out.display()
    ));
    Ok(())
}

/// `phasedp sweep`.
pub fn sweep(common: &Common, args: &SweepArgs) -> Result<()> {
    use crate::sweep::{points, run_point, Shard, Vary};
    let total = Instant::now();
    if !args.merge.is_empty() {
        return merge(common, &args.merge);
    }
    if args.vary.is_empty() || args.vary.len() > 2 {
        return Err(Error::InvalidOption {
            option: "--vary".into(),
            value: format!("given {} times", args.vary.len()),
            allowed: "give one or two --vary KEY=START:STOP:COUNT (or --merge DIR...)".into(),
        });
    }
    let varies: Vec<Vary> = args
        .vary
        .iter()
        .map(|v| Vary::parse(v))
        .collect::<Result<_>>()?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    let base = common.scenario()?;
    let grid = Grid::new(&base);
    let options = args.solve.options(&grid)?;
    let all = points(&varies);
    let mine: Vec<_> = all
        .iter()
        .filter(|(index, _)| shard.is_none_or(|s| index % s.count == s.index))
        .collect();
    // Every point's scenario is checked before any is solved.
    for (_, values) in &mine {
        let mut s = base.clone();
        for (v, &x) in varies.iter().zip(values) {
            s.set_number(&v.key, x)?;
        }
        s.validate()?;
    }
    crate::cone::check_host_memory(
        &grid,
        crate::cone::HOST_BYTES_PER_NODE + 2 * crate::dp::SOLVE_BYTES_PER_NODE,
        "phasedp sweep",
    )?;
    let backend = Backend::open(common.backend)?;
    let bar = if common.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(mine.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "sweep [{elapsed}] {bar:30} {pos}/{len} points, {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    };
    let run = |(index, values): &&(usize, Vec<f64>), options: &SolveOptions| {
        let p = run_point(&backend, &base, &varies, *index, values, options)?;
        bar.set_message(
            p.start_cost_s
                .map_or("unreachable".into(), |t| format!("V = {:.2} ms", t * 1e3)),
        );
        bar.inc(1);
        Ok(p)
    };
    // On the CPU the points run side by side, one march thread each: the march scales to two
    // threads only ~1.5x, whole points scale fully. On a GPU they run one after another.
    let mut results: Vec<crate::sweep::SweepPoint> = match backend {
        Backend::Cpu => {
            use rayon::prelude::*;
            let one = SolveOptions {
                threads: Some(1),
                ..options
            };
            mine.par_iter()
                .map(|p| run(p, &one))
                .collect::<Result<_>>()?
        }
        Backend::Gpu(_) => mine
            .iter()
            .map(|p| run(p, &options))
            .collect::<Result<_>>()?,
    };
    results.sort_by_key(|p| p.index);
    bar.finish_and_clear();
    let keys: Vec<String> = varies.iter().map(|v| v.key.clone()).collect();
    let t_points = total.elapsed().as_secs_f64();
    write_sweep(
        common, &keys, &results, shard, &backend, &base, &grid, t_points, total,
    )?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_sweep(
    common: &Common,
    keys: &[String],
    results: &[crate::sweep::SweepPoint],
    shard: Option<crate::sweep::Shard>,
    backend: &Backend,
    base: &Scenario,
    grid: &Grid,
    t_points: f64,
    total: Instant,
) -> Result<()> {
    let t = Instant::now();
    let reachable = results.iter().filter(|p| p.feasible_from_rest).count();
    let title = format!(
        "Sweep of {}: {} points, {} reachable from rest",
        keys.join(" × "),
        results.len(),
        reachable
    );
    let png = plot::sweep::render(keys, results, &title)?;
    let t_render = t.elapsed().as_secs_f64();
    let mut out = Staged::new(&common.out)?;
    out.write("sweep.csv", |w| {
        use std::io::Write;
        writeln!(w, "{}", crate::sweep::csv_header(keys))?;
        for p in results {
            writeln!(w, "{}", crate::sweep::csv_row(p))?;
        }
        Ok(())
    })?;
    out.write_bytes("sweep.png", &png)?;
    let mut map = summary(
        "sweep",
        base,
        grid,
        backend,
        &[
            ("points", t_points),
            ("render", t_render),
            ("total", total.elapsed().as_secs_f64()),
        ],
    );
    map.insert("keys".into(), json!(keys));
    map.insert("points".into(), json!(results.len()));
    map.insert("reachable_from_rest".into(), json!(reachable));
    map.insert(
        "shard".into(),
        shard.map_or(Value::Null, |s| json!({"index": s.index, "count": s.count})),
    );
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("JSON of plain values");
    out.write_bytes("summary.json", text.as_bytes())?;
    out.commit()?;
    if !common.quiet {
        eprintln!(
            "{title}; {t_points:.3} s; wrote sweep.csv, sweep.png, summary.json to {}",
            common.out.display()
        );
    }
    Ok(())
}

/// `phasedp sweep --merge DIR...`.
fn merge(common: &Common, dirs: &[PathBuf]) -> Result<()> {
    let total = Instant::now();
    let mut keys: Option<Vec<String>> = None;
    let mut all = Vec::new();
    for dir in dirs {
        let path = dir.join("sweep.csv");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::InvalidOption {
            option: "--merge".into(),
            value: dir.display().to_string(),
            allowed: format!("each directory must hold a sweep.csv written by phasedp sweep ({e})"),
        })?;
        let (k, points) = crate::sweep::read_csv(&text, &path.display().to_string())?;
        if keys.as_ref().is_some_and(|known| *known != k) {
            return Err(Error::InvalidOption {
                option: "--merge".into(),
                value: path.display().to_string(),
                allowed: "every shard must sweep the same keys".into(),
            });
        }
        keys = Some(k);
        all.extend(points);
    }
    all.sort_by_key(|p| p.index);
    all.dedup_by_key(|p| p.index);
    let keys = keys.unwrap_or_default();
    let base = common.scenario()?;
    let grid = Grid::new(&base);
    write_sweep(
        common,
        &keys,
        &all,
        None,
        &Backend::Cpu,
        &base,
        &grid,
        0.0,
        total,
    )
}
