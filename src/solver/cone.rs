//! The cone field: `L`, `U` and feasibility at every grid node, and the inputs both backends share.

use crate::error::{Error, Result};
use crate::solver::cpu::common::{ConeParams, GridParams};
use crate::solver::grid::Grid;

/// `L`, `U` (rad/s², NaN where infeasible) and feasibility (0/1) at every node, row-major `(ND, NT)`.
#[derive(Clone, Debug, PartialEq)]
pub struct ConeField {
    /// The grid the field was evaluated on.
    pub grid: Grid,
    /// `L`, rad/s².
    pub lower: Vec<f32>,
    /// `U`, rad/s².
    pub upper: Vec<f32>,
    /// 1 where rolling contact can be kept.
    pub feasible: Vec<u8>,
}

impl ConeField {
    /// The fraction of nodes that are feasible.
    pub fn feasible_fraction(&self) -> f64 {
        let count = self.feasible.iter().filter(|&&f| f != 0).count();
        count as f64 / self.feasible.len() as f64
    }
}

/// Bytes of host memory per node while the field is built: L, U, the u32 flags and the u8 flags.
pub const HOST_BYTES_PER_NODE: usize = 4 + 4 + 4 + 1;

/// What the solver needs from a model of the phase plane, and all it knows of one: the
/// constants of its cone clip in the layout the shader (`shaders/cone.wgsl`, `common.wgsl`) and
/// its CPU twin ([`crate::solver::cpu::common::cone_clip`]) read, with the clip selected by
/// [`ConeParams::model`], and the angle by which its per-column table is offset. The goal comes
/// as [`crate::solver::cpu::common::DpParams`]. The block implements it in
/// `model/tipping`; a second model implements it, and adds its clip beside the block's in the
/// shader and the twin.
pub trait ConeModel {
    /// The cone clip's constants.
    fn cone_params(&self) -> ConeParams;
    /// `φ` of the per-column table `(cos(θ_i + φ), sin(θ_i + φ))` ([`radial_table`]), rad.
    fn radial_offset(&self) -> f64;
    /// The row table of a model of rows ([`crate::solver::cpu::common::MODEL_ROWS`]):
    /// [`ConeParams::row_count`] rows `[a, b, d, c]` at each column of `grid`, column by column;
    /// empty for a model that clips otherwise.
    fn row_table(&self, grid: &Grid) -> Vec<[f32; 4]> {
        let _ = grid;
        Vec::new()
    }
}

/// The model's constants in the layout the shader reads.
pub fn cone_params(model: &dyn ConeModel) -> ConeParams {
    model.cone_params()
}

/// `(cos(θ_i+φ), sin(θ_i+φ))` for every column, in f64 then rounded, so neither backend needs
/// a transcendental function (WGSL allows sin/cos an absolute error of 2⁻¹¹).
pub fn radial_table(model: &dyn ConeModel, grid: &Grid) -> Vec<[f32; 2]> {
    let offset = model.radial_offset();
    (0..grid.nt())
        .map(|i| {
            let (sin, cos) = (grid.theta.coord(i) + offset).sin_cos();
            [cos as f32, sin as f32]
        })
        .collect()
}

/// The grid parameters of a band of `rows` rows starting at `row_offset`.
pub fn grid_params(grid: &Grid, row_offset: usize, rows: usize) -> GridParams {
    GridParams {
        nt: grid.nt() as u32,
        nd: grid.nd() as u32,
        row_offset: row_offset as u32,
        rows: rows as u32,
        theta_min: grid.theta.min as f32,
        theta_step: grid.theta.step() as f32,
        theta_dot_min: grid.theta_dot.min as f32,
        theta_dot_step: grid.theta_dot.step() as f32,
    }
}

/// Host memory available now, in bytes (MemAvailable), if the system says.
pub fn available_memory() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Fails with a clear message when `bytes_per_node` over the grid exceeds available memory.
pub fn check_host_memory(grid: &Grid, bytes_per_node: usize, what: &str) -> Result<()> {
    let need = grid.len().checked_mul(bytes_per_node);
    let have = available_memory();
    match (need, have) {
        (None, _) => Err(too_large(grid, format!("{what} needs more than 2^64 bytes"))),
        (Some(need), Some(have)) if need > have => Err(too_large(
            grid,
            format!(
                "{what} needs {:.1} GiB ({bytes_per_node} bytes per node) but only {:.1} GiB of memory is available",
                need as f64 / GIB,
                have as f64 / GIB
            ),
        )),
        _ => Ok(()),
    }
}

const GIB: f64 = (1u64 << 30) as f64;

pub(crate) fn too_large(grid: &Grid, reason: String) -> Error {
    Error::GridTooLarge {
        nt: grid.nt(),
        nd: grid.nd(),
        reason,
    }
}
