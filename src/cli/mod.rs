//! The command line: arguments turned into the library's options, the library's jobs
//! ([`crate::jobs`]) called, their results printed. No computation and no JSON shapes live here.
//! `main` only calls [`run`].

use crate::error::{Error, Result};
use crate::jobs;
use crate::jobs::Scenario;
use crate::jobs::{Backend, BackendChoice};
use crate::jobs::{Method, SolveOptions};
use crate::progress::CancelFlag;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

mod bar;
pub mod execute;
pub mod plan;
mod problem;
pub use bar::Bar;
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
    /// Closed-loop execution: each family member of a plan (with margins) run on the independent
    /// rigid body without restarts, the palm commanded every period from the measured state:
    /// execution.csv, execution.png, summary.json.
    Execute(execute::ExecuteArgs),
    /// The explorer in a browser: a local web page where you steer β while the block tips (or
    /// take the palm's two joysticks), and re-solve as you change the scenario. Serves until
    /// Ctrl-C.
    #[cfg(feature = "serve")]
    Serve(ServeArgs),
}

/// Options of `serve`.
#[cfg(feature = "serve")]
#[derive(Debug, Args, Clone)]
pub struct ServeArgs {
    /// Where to listen (loopback unless you say otherwise).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "IP:PORT")]
    pub addr: std::net::SocketAddr,
    /// The largest grid a request may ask for, NTxND.
    #[arg(long, default_value = "1024x1024", value_name = "NTxND")]
    pub max_grid: String,
    /// The most simulations (WebSocket connections) at once.
    #[arg(long, default_value_t = 16, value_name = "N")]
    pub max_clients: usize,
    /// Let pages from this origin call the server too (once per origin), e.g.
    /// --allow-origin http://localhost:3000; by default only the server's own page may.
    #[arg(long, value_name = "ORIGIN")]
    pub allow_origin: Vec<String>,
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
    #[arg(long, default_value_t = Method::March, value_name = "march|value-iteration")]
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
    /// Also solve on the nested grid of (N + 1)/2 nodes per axis (the grid's sizes must be odd)
    /// and report Richardson's 2 V_h − V_2h, second order where trusted (solve and reach).
    #[arg(long)]
    pub extrapolate: bool,
}

impl Default for SolveArgs {
    fn default() -> Self {
        SolveArgs {
            method: Method::March,
            dt: None,
            tolerance: 1e-7,
            max_passes: None,
            extrapolate: false,
        }
    }
}

impl SolveArgs {
    /// The library's solver options (checked by the jobs).
    pub fn options(&self) -> Result<SolveOptions> {
        let defaults = SolveOptions::for_method(self.method);
        // Checked here in f64, so that a value f32 cannot hold is named as written.
        if let Some(dt) = self
            .dt
            .filter(|d| !(d.is_finite() && *d > 0.0 && *d < 1e30))
        {
            return Err(Error::option(
                "--dt",
                format!("{dt} s"),
                "must be a positive number of seconds",
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 1e-30 && self.tolerance < 1e30) {
            return Err(Error::option(
                "--tolerance",
                self.tolerance,
                "must be a positive number of seconds",
            ));
        }
        Ok(SolveOptions {
            method: self.method,
            tolerance: self.tolerance as f32,
            max_passes: self.max_passes.unwrap_or(defaults.max_passes),
            dt: self.dt.map(|d| d as f32),
            threads: None,
            extrapolate: self.extrapolate,
        })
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
    /// A phase-plane problem of constraint rows (numpy .npz: s, a, b, c, optional d, start, goal,
    /// sdot_range, optional grid) in place of the block's scenario (`cone`, `solve`, `reach`,
    /// `plan`).
    #[arg(long, global = true, value_name = "FILE.npz")]
    pub problem: Option<PathBuf>,
    /// Grid size NTxND (nodes along θ, along θ̇): shorthand for `--set grid.size=[NT,ND]`.
    #[arg(long, global = true, value_name = "NTxND")]
    pub grid: Option<String>,
    /// auto: a hardware GPU if found, else the CPU; gpu: any wgpu adapter (software counts); cpu.
    #[arg(long, global = true, default_value_t = BackendChoice::Auto, value_name = "auto|gpu|cpu")]
    pub backend: BackendChoice,
    /// Output directory (created if missing).
    #[arg(long, global = true, default_value = "out", value_name = "DIR")]
    pub out: PathBuf,
    /// No progress bars or tables on the terminal.
    #[arg(long, global = true)]
    pub quiet: bool,
}

impl Common {
    /// The problem of `--problem`, loaded, if given; mixing it with `--config` or `--set` is an
    /// error naming both.
    pub fn problem(&self) -> Result<Option<jobs::problem::ProblemInput>> {
        let Some(path) = &self.problem else {
            return Ok(None);
        };
        let mixed = if self.config.is_some() {
            Some("--config")
        } else if !self.set.is_empty() {
            Some("--set")
        } else {
            None
        };
        if let Some(other) = mixed {
            return Err(Error::option(
                "--problem",
                path.display(),
                format!("cannot be combined with {other}: a problem file replaces the block's scenario (give one or the other)"),
            ));
        }
        jobs::problem::ProblemInput::load(path).map(Some)
    }

    /// The grid size of `--grid`, if given.
    pub fn grid_size(&self) -> Result<Option<[usize; 2]>> {
        self.grid.as_deref().map(parse_grid).transpose()
    }

    /// Refuses `--problem` for a command that works on the block alone.
    pub fn block_only(&self, command: &str) -> Result<()> {
        match &self.problem {
            Some(path) => Err(Error::option(
                "--problem",
                path.display(),
                format!("is not taken by `{command}`, which works on the block's scenario (a problem file works with cone, solve, reach and plan)"),
            )),
            None => Ok(()),
        }
    }

    /// The scenario: canonical defaults, then `--config`, then `--set`, then `--grid`, validated.
    pub fn scenario(&self) -> Result<Scenario> {
        let mut overrides = self.set.clone();
        if let Some(text) = &self.grid {
            let [nt, nd] = parse_grid(text)?;
            overrides.push(format!("grid.size=[{nt}, {nd}]"));
        }
        Scenario::load(self.config.as_deref(), &overrides)
    }

    /// Prints a line unless `--quiet`.
    pub fn say(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }
}

/// Parses `NTxND`.
pub fn parse_grid(text: &str) -> Result<[usize; 2]> {
    parse_size("--grid", text)
}

/// Parses `NTxND` given to `option`.
fn parse_size(option: &str, text: &str) -> Result<[usize; 2]> {
    let bad = || {
        Error::option(
            option,
            format!("`{text}`"),
            format!("write NTxND with two whole numbers >= 2, e.g. {option} 1024x1024"),
        )
    };
    let (a, b) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let parse = |s: &str| s.trim().parse::<usize>().map_err(|_| bad());
    Ok([parse(a)?, parse(b)?])
}

/// Runs one invocation; Ctrl-C or SIGTERM stops a computation at its next pass (earlier outputs
/// stay as they were) and lets a commit of files already under way finish.
pub fn run(cli: Cli) -> Result<()> {
    let cancel = CancelFlag::new();
    let flag = cancel.clone();
    // Only the first handler of a process can be installed; tests that call `run` twice keep it.
    let _ = ctrlc::set_handler(move || flag.cancel());
    #[cfg(feature = "serve")]
    if let Some(Command::Serve(args)) = &cli.command {
        cli.common.block_only("serve")?;
        return serve(&cli.common, args, &cancel).map_err(|e| e.spelt(self::flag));
    }
    let progress = Bar::new(cli.common.quiet, cancel);
    let block_only = match &cli.command {
        Some(Command::Sweep(_)) => Some("sweep"),
        Some(Command::Animate(_)) => Some("animate"),
        Some(Command::Execute(_)) => Some("execute"),
        _ => None,
    };
    if let Some(command) = block_only {
        cli.common.block_only(command)?;
    }
    let out = match cli.command {
        Some(Command::Cone) => cone(&cli.common, &progress),
        Some(Command::Solve(args)) => solve(&cli.common, &args, &progress),
        Some(Command::Reach(args)) => reach(&cli.common, &args, &progress),
        Some(Command::Sweep(args)) => sweep(&cli.common, &args, &progress),
        Some(Command::Plan(args)) => plan::plan(&cli.common, &args, &progress),
        Some(Command::Animate(args)) => plan::animate(&cli.common, &args, &progress),
        Some(Command::Execute(args)) => execute::execute(&cli.common, &args, &progress),
        #[cfg(feature = "serve")]
        Some(Command::Serve(_)) => unreachable!("served above"),
        None => solve(&cli.common, &SolveArgs::default(), &progress),
    };
    progress.finish();
    out.map_err(|e| e.spelt(self::flag))
}

/// A library option's name as the command line spells it: `model_error` → `--model-error`
/// (scenario keys, `grid.size`, stay as they are).
pub(crate) fn flag(name: &str) -> String {
    if name.contains('.') {
        name.to_string()
    } else {
        format!("--{}", name.replace('_', "-"))
    }
}

/// `phasedp serve`: listens, prints the URL, serves until Ctrl-C (or SIGTERM) sets `cancel`.
#[cfg(feature = "serve")]
fn serve(common: &Common, args: &ServeArgs, cancel: &CancelFlag) -> Result<()> {
    let scenario = common.scenario()?;
    let max_grid = parse_size("--max-grid", &args.max_grid)?;
    if max_grid.iter().any(|&n| n < 2) {
        return Err(Error::option(
            "--max-grid",
            &args.max_grid,
            "needs at least 2 nodes per axis",
        ));
    }
    if args.max_clients == 0 || args.max_clients > 4096 {
        return Err(Error::option(
            "--max-clients",
            args.max_clients,
            "must be from 1 to 4096 simulations",
        ));
    }
    let backend = Backend::open(common.backend)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::Io {
            action: "start",
            path: "the server's runtime".into(),
            source: e,
        })?;
    let addr = args.addr;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| {
            Error::option("--addr", addr, format!("cannot be listened on: {e}"))
        })?;
        let local = listener.local_addr().unwrap_or(addr);
        if !local.ip().is_loopback() {
            common.say(&format!(
                "phasedp serve: listening on {local}, reachable from other machines (give --addr 127.0.0.1:PORT to keep it local)"
            ));
        }
        println!("phasedp serve: open http://{local}/ in a browser (Ctrl-C stops the server)");
        let options = crate::serve::ServeOptions {
            scenario,
            max_grid,
            max_clients: args.max_clients,
            allow_origins: args.allow_origin.clone(),
            backend,
        };
        let cancel = cancel.clone();
        crate::serve::serve(listener, options, async move {
            while !cancel.is_cancelled() {
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        })
        .await
    })?;
    common.say("phasedp serve: stopped");
    Ok(())
}

/// Opens the backend after checking `--out` (so a bad path is refused before any work).
fn open(common: &Common) -> Result<Backend> {
    crate::jobs::check_out_dir(&common.out)?;
    Backend::open(common.backend)
}

/// `kind (adapter)` of a backend.
fn describe(info: &crate::jobs::BackendInfo) -> String {
    format!(
        "{}{}",
        info.kind,
        info.adapter
            .as_ref()
            .map(|a| format!(" ({a})"))
            .unwrap_or_default()
    )
}

fn wrote(common: &Common, files: &[PathBuf]) -> String {
    format!("wrote {} files to {}", files.len(), common.out.display())
}

/// `phasedp cone`.
pub fn cone(common: &Common, progress: &Bar) -> Result<()> {
    if let Some(input) = common.problem()? {
        return problem::cone(common, &input, progress);
    }
    let scenario = common.scenario()?;
    let backend = open(common)?;
    let grid = crate::jobs::Grid::new(&scenario);
    common.say(&format!(
        "phasedp cone: grid {}x{} on {}",
        grid.nt(),
        grid.nd(),
        describe(&backend.info())
    ));
    let result = jobs::cone::cone(&scenario, &backend, progress)?;
    let saved = result.save(&common.out)?;
    let b = result.at_start;
    common.say(&format!(
        "feasible fraction {:.4}; at the start L = {}, U = {} rad/s²",
        result.field.feasible_fraction(),
        b.map_or("-".into(), |b| format!("{:.4}", b.lower)),
        b.map_or("-".into(), |b| format!("{:.4}", b.upper)),
    ));
    if let Some(reason) = &result.unreachable_reason {
        common.say(reason);
    }
    common.say(&format!(
        "{}; {}",
        phases(&saved.timings),
        wrote(common, &saved.files)
    ));
    Ok(())
}

/// The passes, the residual and the files of a solve.
fn say_passes(common: &Common, s: &jobs::Solution, saved: &jobs::Saved) {
    common.say(&format!(
        "{} ({} passes, residual {:.2e} s{}); {}",
        phases(&saved.timings),
        s.passes,
        s.residual,
        if s.converged { "" } else { ", NOT converged" },
        wrote(common, &saved.files)
    ));
}

/// `phase 0.123 s, ...` of the timings, without the total.
fn phases(timings: &[(String, f64)]) -> String {
    timings
        .iter()
        .filter(|(k, _)| k != "total")
        .map(|(k, v)| format!("{k} {v:.3} s"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn header(common: &Common, command: &str, scenario: &Scenario, method: Method, backend: &Backend) {
    let grid = crate::jobs::Grid::new(scenario);
    common.say(&format!(
        "phasedp {command}: grid {}x{}, {:?} on {}",
        grid.nt(),
        grid.nd(),
        method,
        describe(&backend.info())
    ));
}

/// `phasedp solve` (and `phasedp` with no command).
pub fn solve(common: &Common, args: &SolveArgs, progress: &Bar) -> Result<()> {
    if let Some(input) = common.problem()? {
        return problem::solve(common, args, &input, progress);
    }
    let scenario = common.scenario()?;
    let options = args.options()?;
    let backend = open(common)?;
    header(common, "solve", &scenario, options.method, &backend);
    let result = jobs::solve::solve(&scenario, &options, &backend, progress)?;
    progress.finish();
    let saved = result.save(&common.out)?;
    match result.start_cost_s {
        Some(c) => common.say(&format!(
            "V(start) = {:.3} ms; rollout {:.3} ms, {}",
            c * 1e3,
            result.rollout.duration() * 1e3,
            if result.rollout.reached_goal {
                "reached the goal"
            } else {
                "did NOT reach the goal"
            }
        )),
        None => common.say(&format!(
            "{} (start_cost_s: null)",
            result
                .unreachable_reason
                .as_deref()
                .unwrap_or("the goal cannot be reached from the start")
        )),
    }
    say_passes(common, &result.solution, &saved);
    Ok(())
}

/// `phasedp reach`.
pub fn reach(common: &Common, args: &ReachArgs, progress: &Bar) -> Result<()> {
    let budget = match (args.budget, args.budget_factor) {
        (Some(b), _) => jobs::reach::Budget::Seconds(b),
        (None, Some(k)) => jobs::reach::Budget::Factor(k),
        (None, None) => jobs::reach::Budget::default(),
    };
    budget.validate()?;
    let options = args.solve.options()?;
    let r = if let Some(input) = common.problem()? {
        let backend = open(common)?;
        problem::header(common, "reach", &input, Some(options.method), &backend)?;
        jobs::reach::reach_problem(
            &input,
            common.grid_size()?,
            &options,
            budget,
            &backend,
            progress,
        )?
    } else {
        let scenario = common.scenario()?;
        let backend = open(common)?;
        header(common, "reach", &scenario, options.method, &backend);
        jobs::reach::reach(&scenario, &options, budget, &backend, progress)?
    };
    progress.finish();
    let saved = r.save(&common.out)?;
    match (r.start_cost_s, r.budget) {
        (Some(t), Some(b)) if r.areas.funnel.nodes == 0 => common.say(&format!(
            "V(start) = {:.3} ms; the budget {:.3} ms is below what the grid can do: the funnel is empty",
            t * 1e3,
            b * 1e3
        )),
        (Some(t), Some(b)) => common.say(&format!(
            "V(start) = {:.3} ms{}; funnel within {:.3} ms: {:.4} rad²/s, {:.2}% of the feasible area",
            t * 1e3,
            r.t_star_s
                .map_or(String::new(), |x| format!(" (exact T* = {:.3} ms)", x * 1e3)),
            b * 1e3,
            r.areas.funnel.area,
            r.areas.funnel.fraction_of_feasible * 100.0
        )),
        _ => common.say(&format!(
            "{}: no funnel (start_cost_s, t_star_s and budget_s: null)",
            r.unreachable_reason.as_deref().unwrap_or("the goal cannot be reached from the start")
        )),
    }
    common.say(&format!(
        "{}; {}",
        phases(&saved.timings),
        wrote(common, &saved.files)
    ));
    Ok(())
}

/// `phasedp sweep`.
pub fn sweep(common: &Common, args: &SweepArgs, progress: &Bar) -> Result<()> {
    let result = if !args.merge.is_empty() {
        if !args.vary.is_empty() || args.shard.is_some() {
            return Err(Error::option(
                "--merge",
                args.merge
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" "),
                "joins finished shards: give it without --vary and --shard",
            ));
        }
        crate::jobs::check_out_dir(&common.out)?;
        jobs::sweep::merge(&args.merge, progress)?
    } else {
        let vary = args
            .vary
            .iter()
            .map(|v| crate::jobs::sweep::table::Vary::parse(v))
            .collect::<Result<Vec<_>>>()?;
        crate::jobs::sweep::table::check_varies(&vary)?;
        let shard = args
            .shard
            .as_deref()
            .map(crate::jobs::sweep::table::Shard::parse)
            .transpose()?;
        let scenario = common.scenario()?;
        let options = jobs::sweep::SweepOptions {
            vary,
            shard,
            solve: args.solve.options()?,
        };
        let backend = open(common)?;
        jobs::sweep::sweep(&scenario, &options, &backend, progress)?
    };
    progress.finish();
    let saved = result.save(&common.out)?;
    if let Some((k, why)) = result.unreachable.first() {
        let others = result.unreachable.len() - 1;
        common.say(&format!(
            "point {k}: {why}{}",
            match others {
                0 => String::new(),
                n => format!(
                    " ({n} more unreachable point{}: see summary.json)",
                    if n == 1 { "" } else { "s" }
                ),
            }
        ));
    }
    common.say(&format!(
        "{}; {}; wrote sweep.csv, sweep.png, summary.json to {}",
        result.title(),
        phases(&saved.timings),
        common.out.display()
    ));
    Ok(())
}
