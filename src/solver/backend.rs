//! One interface over the two backends: the rest of the program does not know which ran.

use crate::error::{Error, Result};
use crate::solver::cone::{check_host_memory, ConeField, ConeModel, HOST_BYTES_PER_NODE};
use crate::solver::cone::{grid_params, radial_table};
use crate::solver::cpu;
use crate::solver::gpu::{self, context::AdapterChoice, GpuContext};
use crate::solver::grid::Grid;
use serde::Serialize;

/// What `--backend` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// A hardware GPU if one is found, else the CPU.
    #[default]
    Auto,
    /// Any wgpu adapter (a software Vulkan driver counts); an error if none.
    Gpu,
    /// The CPU twins, on every core.
    Cpu,
}

impl BackendChoice {
    /// Every choice, as the command line spells it.
    pub const ALL: [BackendChoice; 3] =
        [BackendChoice::Auto, BackendChoice::Gpu, BackendChoice::Cpu];

    /// `auto`, `gpu` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
        }
    }
}

impl std::fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BackendChoice {
    type Err = Error;

    fn from_str(text: &str) -> Result<BackendChoice> {
        BackendChoice::ALL
            .into_iter()
            .find(|b| b.name() == text.trim())
            .ok_or_else(|| Error::option("backend", text, "must be `auto`, `gpu` or `cpu`"))
    }
}

/// The backend that runs the stages.
#[derive(Debug)]
pub enum Backend {
    /// The CPU twins, parallel over rayon's threads.
    Cpu,
    /// A wgpu device with every stage's pipeline.
    Gpu(Box<GpuContext>),
}

/// The `"backend"` object of summary.json.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BackendInfo {
    /// `"gpu"` or `"cpu"`.
    pub kind: &'static str,
    /// The adapter's name, or null on the CPU.
    pub adapter: Option<String>,
    /// The adapter's device type (`DiscreteGpu`, `Cpu`, ...), or null on the CPU.
    pub device_type: Option<String>,
    /// The graphics API (`Vulkan`, ...), or null on the CPU.
    pub api: Option<String>,
    /// Host threads the CPU path uses.
    pub threads: usize,
    /// What the GPU did for the job so far (summary.json's `"gpu"`, beside `"backend"`), or
    /// `None` on the CPU.
    #[serde(skip)]
    pub gpu_work: Option<crate::solver::gpu::work::GpuWork>,
}

impl Backend {
    /// Opens the backend `choice` asks for.
    pub fn open(choice: BackendChoice) -> Result<Backend> {
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Auto => Ok(match GpuContext::new(AdapterChoice::Hardware) {
                Ok(Some(mut gpu)) => {
                    gpu.fallback_to_cpu = true;
                    Backend::Gpu(Box::new(gpu))
                }
                // `auto` never fails for want of a GPU: a device that cannot be opened is none.
                Ok(None) | Err(_) => Backend::Cpu,
            }),
            BackendChoice::Gpu => match GpuContext::new(AdapterChoice::Any)? {
                Some(gpu) => Ok(Backend::Gpu(Box::new(gpu))),
                None => Err(Error::NoAdapter),
            },
        }
    }

    /// Whether a job may run on the CPU where this backend cannot take a grid (`--backend auto`
    /// with a GPU).
    pub fn falls_back(&self) -> bool {
        matches!(self, Backend::Gpu(gpu) if gpu.fallback_to_cpu)
    }

    /// What ran, for summary.json and the terminal.
    pub fn info(&self) -> BackendInfo {
        let threads = rayon::current_num_threads();
        match self {
            Backend::Cpu => BackendInfo {
                kind: "cpu",
                adapter: None,
                device_type: None,
                api: None,
                threads,
                gpu_work: None,
            },
            Backend::Gpu(gpu) => BackendInfo {
                kind: "gpu",
                adapter: Some(gpu.info.name.clone()),
                device_type: Some(format!("{:?}", gpu.info.device_type)),
                api: Some(format!("{:?}", gpu.info.backend)),
                threads,
                gpu_work: Some(crate::solver::gpu::work::current()),
            },
        }
    }

    /// The cone field `[L, U]` and feasibility at every node of `grid`.
    pub fn cone_field(&self, model: &dyn ConeModel, grid: &Grid) -> Result<ConeField> {
        check_host_memory(grid, HOST_BYTES_PER_NODE, "the cone field")?;
        let n = grid.len();
        let mut lower = vec![0.0f32; n];
        let mut upper = vec![0.0f32; n];
        let mut flags = vec![0u32; n];
        match self {
            Backend::Cpu => cpu::cone::cone_field(
                &model.cone_params(),
                &grid_params(grid, 0, grid.nd()),
                &radial_table(model, grid),
                &model.row_table(grid),
                &mut lower,
                &mut upper,
                &mut flags,
            ),
            Backend::Gpu(gpu) => {
                gpu::cone::cone_field(gpu, model, grid, &mut lower, &mut upper, &mut flags)?
            }
        }
        Ok(ConeField {
            grid: *grid,
            lower,
            upper,
            feasible: flags.into_iter().map(|f| f as u8).collect(),
        })
    }
}

/// Reports a solver pass (`pass N{what}, residual R s`) to `progress`; whether to go on.
fn report_pass(
    progress: &dyn crate::progress::Progress,
    options: &crate::solver::dp::SolveOptions,
    passes: u32,
    residual: f32,
    what: &str,
) -> bool {
    progress.update(
        "pass",
        passes as u64,
        options.max_passes as u64,
        &format!("pass {passes}{what}, residual {residual:.3e} s"),
    );
    !progress.cancelled()
}

impl Backend {
    /// Solves the cost-to-go of `problem`, calling `on_pass(passes, residual_s)` after each pass.
    /// Value iteration's step is `options.dt`, else `problem.dp.dt` where positive, else
    /// [`crate::solver::dp::default_dt`].
    pub fn solve(
        &self,
        problem: &crate::solver::dp::Problem,
        options: &crate::solver::dp::SolveOptions,
        mut on_pass: impl FnMut(u32, f32),
    ) -> Result<crate::solver::dp::Solution> {
        self.solve_until(
            problem,
            options,
            &mut |p, r| {
                on_pass(p, r);
                true
            },
            &|| false,
        )
    }

    /// [`Backend::solve`] reporting to `progress` and stopping with [`Error::Cancelled`] at the
    /// first pass after `progress` says it is cancelled.
    pub fn solve_with(
        &self,
        problem: &crate::solver::dp::Problem,
        options: &crate::solver::dp::SolveOptions,
        progress: &dyn crate::progress::Progress,
    ) -> Result<crate::solver::dp::Solution> {
        if progress.cancelled() {
            return Err(Error::Cancelled);
        }
        let mut cancelled = false;
        let solution = self.solve_until(
            problem,
            options,
            &mut |passes, residual| {
                cancelled = !report_pass(progress, options, passes, residual, "");
                !cancelled
            },
            &|| progress.cancelled(),
        )?;
        if cancelled || progress.cancelled() {
            return Err(Error::Cancelled);
        }
        Ok(solution)
    }

    /// [`Backend::solve_with`] for several independent problems. On a GPU the march runs the
    /// problems of one grid as batches: every dispatch backs up the same half-column of each, so
    /// a batch costs about the dispatches of its slowest problem (the points of a sweep,
    /// time-to-go and time-to-come). On the CPU, where the options leave the threads to it, the
    /// marches run side by side, the cores shared among them (a march's columns follow one
    /// another, so two marches on a core each scale better than one on two; the values are the
    /// same on any number of threads). Elsewhere they run one after another.
    pub fn solve_many(
        &self,
        problems: &[&crate::solver::dp::Problem],
        options: &crate::solver::dp::SolveOptions,
        progress: &dyn crate::progress::Progress,
    ) -> Result<Vec<crate::solver::dp::Solution>> {
        let march = options.method == crate::solver::dp::Method::March;
        let gpu = match self {
            Backend::Gpu(gpu) if march && problems.len() > 1 => gpu,
            Backend::Cpu if march && problems.len() > 1 && options.threads.is_none() => {
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                if cores >= problems.len() {
                    return self.solve_side_by_side(problems, options, cores, progress);
                }
                return problems
                    .iter()
                    .map(|p| self.solve_with(p, options, progress))
                    .collect();
            }
            _ => {
                return problems
                    .iter()
                    .map(|p| self.solve_with(p, options, progress))
                    .collect()
            }
        };
        for p in problems {
            options.validate(&p.grid, None)?;
            check_host_memory(
                &p.grid,
                crate::solver::dp::SOLVE_BYTES_PER_NODE,
                "the solve",
            )?;
        }
        if progress.cancelled() {
            return Err(Error::Cancelled);
        }
        let mut cancelled = false;
        let what = format!(" of {} marches", problems.len());
        let solutions = gpu::march::march_many(gpu, problems, options, |passes, residual| {
            cancelled = !report_pass(progress, options, passes, residual, &what);
            !cancelled
        })?;
        if cancelled {
            return Err(Error::Cancelled);
        }
        Ok(solutions)
    }

    /// The CPU marches of `problems` at once, each on its share of `cores` threads.
    fn solve_side_by_side(
        &self,
        problems: &[&crate::solver::dp::Problem],
        options: &crate::solver::dp::SolveOptions,
        cores: usize,
        progress: &dyn crate::progress::Progress,
    ) -> Result<Vec<crate::solver::dp::Solution>> {
        let share = crate::solver::dp::SolveOptions {
            threads: Some(cores / problems.len()),
            ..*options
        };
        std::thread::scope(|scope| {
            let runs: Vec<_> = problems
                .iter()
                .map(|p| scope.spawn(move || self.solve_with(p, &share, progress)))
                .collect();
            runs.into_iter()
                .map(|run| run.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        })
    }

    /// The solvers, with `on_pass` returning whether to go on; the CPU march also asks `stop`
    /// within a pass, every [`cpu::runtime::STOP_POLL_COLUMNS`] columns (a first pass at 4097²
    /// takes over a second).
    fn solve_until(
        &self,
        problem: &crate::solver::dp::Problem,
        options: &crate::solver::dp::SolveOptions,
        on_pass: &mut dyn FnMut(u32, f32) -> bool,
        stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<crate::solver::dp::Solution> {
        use crate::solver::dp::{Method, Solution};
        options.validate(&problem.grid, None)?;
        check_host_memory(
            &problem.grid,
            crate::solver::dp::SOLVE_BYTES_PER_NODE,
            "the solve",
        )?;
        // Value iteration's dt: the options', else the problem's, else the default rule.
        let with_dt;
        let problem = match options.method {
            Method::ValueIteration => {
                let dt = options
                    .dt
                    .filter(|&d| d > 0.0)
                    .or(Some(problem.dp.dt).filter(|&d| d > 0.0))
                    .unwrap_or_else(|| {
                        crate::solver::dp::default_dt(
                            &problem.grid,
                            Some(problem.dp.goal_theta_dot()),
                        )
                    });
                let dp = problem.value_iteration_dp();
                if dt == problem.dp.dt && dp == problem.dp {
                    problem
                } else {
                    let mut p = problem.clone();
                    p.dp = dp;
                    p.dp.dt = dt;
                    with_dt = p;
                    &with_dt
                }
            }
            Method::March => problem,
        };
        match (self, options.method) {
            (Backend::Cpu, Method::March) => {
                // A worker per MARCH_ROWS_PER_WORKER rows of a column at most: below that a
                // column's work is a few microseconds, and a barrier per column costs more than
                // a second worker saves (129², 2 cores: 4–6 ms alone, 5–33 ms with two).
                let rows = problem.grid.nd() / cpu::runtime::MARCH_ROWS_PER_WORKER;
                let threads = options.threads.unwrap_or_else(|| {
                    std::thread::available_parallelism()
                        .map_or(1, |n| n.get())
                        .min(rows.max(1))
                });
                let out = cpu::runtime::march_with(
                    &problem.march_inputs(),
                    threads,
                    options.max_passes,
                    options.tolerance,
                    cpu::runtime::SOLO_AFTER_SLOW_WAITS,
                    on_pass,
                    stop,
                );
                Ok(Solution {
                    method: Method::March,
                    converged: out.residual <= options.tolerance,
                    value: out.value,
                    policy: out.policy,
                    rims: out.rims,
                    passes: out.passes,
                    residual: out.residual,
                })
            }
            (Backend::Cpu, Method::ValueIteration) => {
                let (value, policy, passes, residual) = cpu::value_iteration::value_iteration(
                    &cpu::value_iteration::ViInputs {
                        cone: &problem.cone,
                        grid: &problem.grid_params,
                        dp: &problem.dp,
                        lower: &problem.lower,
                        upper: &problem.upper,
                    },
                    options.tolerance,
                    options.max_passes,
                    on_pass,
                );
                Ok(Solution {
                    method: Method::ValueIteration,
                    converged: residual <= options.tolerance,
                    value,
                    policy,
                    rims: Vec::new(),
                    passes,
                    residual,
                })
            }
            (Backend::Gpu(gpu), Method::March) => gpu::march::march(gpu, problem, options, on_pass),
            (Backend::Gpu(gpu), Method::ValueIteration) => {
                gpu::value_iteration::value_iteration(gpu, problem, options, on_pass)
            }
        }
    }
}
