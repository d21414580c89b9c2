//! Dispatch of stage `cone_field` (shaders/cone.wgsl), in bands of rows that fit the device.

use super::context::GpuContext;
use crate::error::Result;
use crate::solver::cone::{grid_params, radial_table, too_large, ConeModel};
use crate::solver::grid::Grid;
use crate::solver::stages::CONE_FIELD;
use wgpu::util::DeviceExt;

/// The most bytes one band's output buffer holds: bounds device memory and keeps bands pipelined.
const MAX_BAND_BYTES: u64 = 64 << 20;

/// Rows per band: each output buffer within the device's binding limit and `MAX_BAND_BYTES`,
/// and the band's row count within the dispatch limit.
pub fn band_rows(gpu: &GpuContext, grid: &Grid) -> Result<usize> {
    let row_bytes = grid.nt() as u64 * 4;
    let max_bytes = gpu.max_binding_bytes().min(MAX_BAND_BYTES.max(row_bytes));
    if row_bytes > gpu.max_binding_bytes() {
        return Err(too_large(
            grid,
            format!(
                "one row of {} nodes needs {row_bytes} bytes but the GPU binds at most {} bytes per buffer",
                grid.nt(),
                gpu.max_binding_bytes()
            ),
        ));
    }
    let groups_x = grid.nt().div_ceil(gpu.wg_size as usize);
    let max_groups = gpu.limits.max_compute_workgroups_per_dimension as usize;
    if groups_x > max_groups {
        return Err(too_large(
            grid,
            format!(
                "{groups_x} workgroups per row exceed the GPU's dispatch limit of {max_groups}"
            ),
        ));
    }
    let rows = (max_bytes / row_bytes) as usize;
    Ok(rows.min(max_groups).min(grid.nd()).max(1))
}

/// Evaluates `[L, U]` and feasibility on the GPU; outputs are row-major over the whole grid.
pub fn cone_field(
    gpu: &GpuContext,
    model: &dyn ConeModel,
    grid: &Grid,
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) -> Result<()> {
    let rows_per_band = band_rows(gpu, grid)?;
    gpu.scoped("the cone field", || {
        cone_field_in_bands(gpu, model, grid, rows_per_band, lower, upper, feasible)
    })
}

/// [`cone_field`] in bands of `rows_per_band` rows (at most what [`band_rows`] allows).
pub fn cone_field_in_bands(
    gpu: &GpuContext,
    model: &dyn ConeModel,
    grid: &Grid,
    rows_per_band: usize,
    lower: &mut [f32],
    upper: &mut [f32],
    feasible: &mut [u32],
) -> Result<()> {
    let device = &gpu.device;
    let stage = gpu.pipeline(&CONE_FIELD);
    let rows_per_band = rows_per_band.clamp(1, band_rows(gpu, grid)?);
    let nt = grid.nt();
    let band_bytes = (rows_per_band * nt * 4) as u64;

    let radial_table = radial_table(model, grid);
    let row_table = super::buffers::non_empty(model.row_table(grid));
    super::work::uploaded(
        (std::mem::size_of::<crate::solver::cpu::common::ConeParams>()
            + std::mem::size_of_val(radial_table.as_slice())
            + std::mem::size_of_val(row_table.as_slice())) as u64,
    );
    super::work::banded(grid.nd().div_ceil(rows_per_band) as u64);
    let cone = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("cone"),
        contents: bytemuck::bytes_of(&model.cone_params()),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let grid_buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("grid"),
        size: std::mem::size_of::<crate::solver::cpu::common::GridParams>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let radial = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("radial"),
        contents: bytemuck::cast_slice(&radial_table),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let rows = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("rows"),
        contents: bytemuck::cast_slice(&row_table),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let output = |label| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: band_bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    };
    let outputs = [output("lower"), output("upper"), output("feasible")];
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: band_bytes * 3,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = super::buffers::bind_group(
        gpu,
        stage,
        &[
            ("cone", cone.as_entire_binding()),
            ("grid", grid_buf.as_entire_binding()),
            ("radial", radial.as_entire_binding()),
            ("rows", rows.as_entire_binding()),
            ("lower", outputs[0].as_entire_binding()),
            ("upper", outputs[1].as_entire_binding()),
            ("feasible", outputs[2].as_entire_binding()),
        ],
    )?;

    let mut row_offset = 0;
    while row_offset < grid.nd() {
        let rows = rows_per_band.min(grid.nd() - row_offset);
        let bytes = (rows * nt * 4) as u64;
        let params = grid_params(grid, row_offset, rows);
        gpu.queue
            .write_buffer(&grid_buf, 0, bytemuck::bytes_of(&params));
        super::work::uploaded(std::mem::size_of_val(&params) as u64);
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&stage.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(nt.div_ceil(gpu.wg_size as usize) as u32, rows as u32, 1);
        }
        super::work::dispatched(1);
        super::work::read_back(bytes * 3);
        for (k, buffer) in outputs.iter().enumerate() {
            encoder.copy_buffer_to_buffer(buffer, 0, &readback, k as u64 * band_bytes, bytes);
        }
        gpu.queue.submit([encoder.finish()]);

        let range = row_offset * nt..(row_offset + rows) * nt;
        super::buffers::read_back(gpu, &readback, band_bytes, bytes, |k, data| match k {
            0 => lower[range.clone()].copy_from_slice(bytemuck::cast_slice(data)),
            1 => upper[range.clone()].copy_from_slice(bytemuck::cast_slice(data)),
            _ => feasible[range.clone()].copy_from_slice(bytemuck::cast_slice(data)),
        })?;
        row_offset += rows;
    }
    Ok(())
}
