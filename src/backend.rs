//! One interface over the two backends: the rest of the program does not know which ran.

use crate::cone::{check_host_memory, ConeField, HOST_BYTES_PER_NODE};
use crate::cone::{cone_params, grid_params, radial_table};
use crate::cpu;
use crate::error::{Error, Result};
use crate::gpu::{self, context::AdapterChoice, GpuContext};
use crate::grid::Grid;
use crate::model::TippingModel;
use serde::Serialize;

/// What `--backend` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum BackendChoice {
    /// A hardware GPU if one is found, else the CPU.
    #[default]
    Auto,
    /// Any wgpu adapter (a software Vulkan driver counts); an error if none.
    Gpu,
    /// The CPU twins, on every core.
    Cpu,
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
}

impl Backend {
    /// Opens the backend `choice` asks for.
    pub fn open(choice: BackendChoice) -> Result<Backend> {
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Auto => Ok(match GpuContext::new(AdapterChoice::Hardware)? {
                Some(gpu) => Backend::Gpu(Box::new(gpu)),
                None => Backend::Cpu,
            }),
            BackendChoice::Gpu => match GpuContext::new(AdapterChoice::Any)? {
                Some(gpu) => Ok(Backend::Gpu(Box::new(gpu))),
                None => Err(Error::NoAdapter),
            },
        }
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
            },
            Backend::Gpu(gpu) => BackendInfo {
                kind: "gpu",
                adapter: Some(gpu.info.name.clone()),
                device_type: Some(format!("{:?}", gpu.info.device_type)),
                api: Some(format!("{:?}", gpu.info.backend)),
                threads,
            },
        }
    }

    /// The cone field `[L, U]` and feasibility at every node of `grid`.
    pub fn cone_field(&self, model: &TippingModel, grid: &Grid) -> Result<ConeField> {
        check_host_memory(grid, HOST_BYTES_PER_NODE, "the cone field")?;
        let n = grid.len();
        let mut lower = vec![0.0f32; n];
        let mut upper = vec![0.0f32; n];
        let mut flags = vec![0u32; n];
        match self {
            Backend::Cpu => cpu::cone::cone_field(
                &cone_params(model),
                &grid_params(grid, 0, grid.nd()),
                &radial_table(model, grid),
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

impl Backend {
    /// Solves the cost-to-go of `problem`, calling `on_pass(passes, residual_s)` after each pass.
    pub fn solve(
        &self,
        problem: &crate::dp::Problem,
        options: &crate::dp::SolveOptions,
        mut on_pass: impl FnMut(u32, f32),
    ) -> Result<crate::dp::Solution> {
        use crate::dp::{Method, Solution};
        check_host_memory(&problem.grid, crate::dp::SOLVE_BYTES_PER_NODE, "the solve")?;
        match (self, options.method) {
            (Backend::Cpu, Method::March) => {
                let threads = options
                    .threads
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
                let out = cpu::march::march(
                    &problem.march_inputs(),
                    threads,
                    options.max_passes,
                    options.tolerance,
                    &mut on_pass,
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
                    problem,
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
