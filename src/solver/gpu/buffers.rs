//! Small helpers for the stages' buffers.

use super::GpuContext;
use crate::error::{Error, Result};
use wgpu::util::DeviceExt;

/// A buffer initialised with `data`.
pub fn init<T: bytemuck::Pod>(
    gpu: &GpuContext,
    label: &str,
    data: &[T],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    super::work::uploaded(std::mem::size_of_val(data) as u64);
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(data),
            usage,
        })
}

/// A storage buffer initialised with `data`, readable back.
pub fn storage<T: bytemuck::Pod>(gpu: &GpuContext, label: &str, data: &[T]) -> wgpu::Buffer {
    init(
        gpu,
        label,
        data,
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
    )
}

/// A storage buffer of `bytes` bytes that a stage fills, readable back (nothing uploaded).
pub fn empty(gpu: &GpuContext, label: &str, bytes: u64) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// A uniform buffer holding `value`.
pub fn uniform<T: bytemuck::Pod>(gpu: &GpuContext, label: &str, value: &T) -> wgpu::Buffer {
    init(
        gpu,
        label,
        std::slice::from_ref(value),
        wgpu::BufferUsages::UNIFORM,
    )
}

/// Fails with a clear message when one buffer of `bytes` exceeds the device's binding limit.
pub fn check_fits(
    gpu: &GpuContext,
    grid: &crate::solver::grid::Grid,
    bytes: u64,
    what: &str,
) -> Result<()> {
    if bytes > gpu.max_binding_bytes() {
        return Err(crate::solver::cone::too_large(
            grid,
            format!(
                "{what} needs a {bytes}-byte buffer but the GPU binds at most {} bytes; use the CPU backend or a smaller grid",
                gpu.max_binding_bytes()
            ),
        ));
    }
    Ok(())
}

/// Binds each buffer at the binding its name has in the stage's description
/// ([`crate::solver::stages::Stage::bindings`]): the order of `named` does not matter, and a name the
/// stage does not have, or a binding left without a buffer, is an error.
pub fn bind_group(
    gpu: &GpuContext,
    stage: &super::context::StagePipeline,
    named: &[(&str, wgpu::BindingResource)],
) -> Result<wgpu::BindGroup> {
    let bindings = stage.stage.bindings;
    let mut entries = Vec::with_capacity(bindings.len());
    for (k, binding) in bindings.iter().enumerate() {
        let resource = named
            .iter()
            .find(|(name, _)| *name == binding.name)
            .map(|(_, r)| r.clone())
            .ok_or_else(|| {
                gpu.error(&format!(
                    "stage {} binds no buffer to `{}`",
                    stage.stage.name, binding.name
                ))
            })?;
        entries.push(wgpu::BindGroupEntry {
            binding: k as u32,
            resource,
        });
    }
    if let Some((name, _)) = named
        .iter()
        .find(|(name, _)| !bindings.iter().any(|b| b.name == *name))
    {
        return Err(gpu.error(&format!(
            "stage {} has no binding `{name}`",
            stage.stage.name
        )));
    }
    Ok(gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(stage.stage.name),
        layout: &stage.layout,
        entries: &entries,
    }))
}

/// Copies `buffer` back to the host (blocking).
pub fn read<T: bytemuck::Pod>(gpu: &GpuContext, buffer: &wgpu::Buffer) -> Result<Vec<T>> {
    let size = buffer.size();
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = gpu.device.create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    gpu.queue.submit([encoder.finish()]);
    let mut out: Vec<T> = Vec::new();
    super::work::read_back(size);
    read_back(gpu, &staging, size, size, |_, data| {
        out = bytemuck::pod_collect_to_vec(data);
    })?;
    Ok(out)
}

/// The residual buffer's one value: the largest change of a pass, as f32 bits.
pub fn residual(gpu: &GpuContext, buffer: &wgpu::Buffer) -> Result<f32> {
    let bits: Vec<u32> = read(gpu, buffer)?;
    bits.first()
        .map(|b| f32::from_bits(*b))
        .ok_or_else(|| Error::Gpu("empty residual buffer".into()))
}

/// Maps `readback`, hands each of its regions `k` (of `bytes` bytes, `stride` apart) to `sink`.
pub(crate) fn read_back(
    gpu: &GpuContext,
    readback: &wgpu::Buffer,
    stride: u64,
    bytes: u64,
    mut sink: impl FnMut(usize, &[u8]),
) -> Result<()> {
    let regions = (readback.size() / stride) as usize;
    let slice = readback.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.wait()?;
    rx.recv()
        .map_err(|_| Error::Gpu("the readback was dropped".into()))?
        .map_err(|e| Error::Gpu(format!("cannot map the readback buffer: {e}")))?;
    {
        let view = slice
            .get_mapped_range()
            .map_err(|e| Error::Gpu(format!("cannot read the mapped buffer: {e}")))?;
        for k in 0..regions {
            let start = k as u64 * stride;
            sink(k, &view[start as usize..(start + bytes) as usize]);
        }
    }
    readback.unmap();
    Ok(())
}

/// `table`, or one zeroed element where it is empty (a binding cannot be empty): the row table
/// of a model that has none.
pub fn non_empty(mut table: Vec<[f32; 4]>) -> Vec<[f32; 4]> {
    if table.is_empty() {
        table.push([0.0; 4]);
    }
    table
}
