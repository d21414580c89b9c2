//! The GPU context: adapter selection, device, and one pipeline per stage, made once.

use crate::error::{Error, Result};
use crate::solver::stages::{self, Access, Stage};
use std::collections::HashMap;

/// Workgroup size of the 1-D-per-row stages (WGSL `override WG_SIZE`) on a hardware GPU.
pub const WG_SIZE: u32 = 256;

/// The same on a software rasteriser (device type `Cpu`): llvmpipe runs a workgroup as
/// coroutines of 8 lanes, all of which pass every barrier, so a march walking a run of columns
/// (a barrier after each, invocation 0 alone computing the rim) took 1.0–1.16 s at 1024² with
/// workgroups of 32 against 1.51–1.59 s with 256 (BENCHMARKS.md).
pub const SOFTWARE_WG_SIZE: u32 = 32;

/// A stage's compiled pipeline and the bind-group layout derived from its description.
#[derive(Debug)]
pub struct StagePipeline {
    /// The stage this pipeline runs.
    pub stage: Stage,
    /// The compute pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Group 0's layout, derived from `stage.bindings`.
    pub layout: wgpu::BindGroupLayout,
}

/// Instance, adapter, device, queue and pipelines: create once, reuse for every dispatch.
#[derive(Debug)]
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name, backend and device type.
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with (the adapter's real limits).
    pub limits: wgpu::Limits,
    /// Invocations per workgroup of the 1-D stages: [`WG_SIZE`], or [`SOFTWARE_WG_SIZE`] on a
    /// software rasteriser.
    pub wg_size: u32,
    /// Whether a job may run on the CPU instead when this device cannot take a grid (set for
    /// `--backend auto`).
    pub fallback_to_cpu: bool,
    /// How the march spreads a pass over dispatches (from `PHASEDP_GPU_MARCH` when set).
    pub march_shape: MarchShape,
    /// Columns per dispatch of a run where set; else as many as keep within llvmpipe's loop
    /// limit ([`crate::solver::gpu::march::columns_per_dispatch`]). For tests, and for tuning on hardware.
    pub march_run_columns: Option<u32>,
    /// The first error the driver reported outside an error scope (instead of wgpu's default
    /// handler, which panics).
    uncaptured: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    pipelines: HashMap<&'static str, StagePipeline>,
}

/// How the march spreads one pass over dispatches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarchShape {
    /// [`MarchShape::SeveralColumns`] on a software rasteriser (device type `Cpu`, whose few
    /// threads run the workgroups one after another anyway, and where a dispatch has a fixed
    /// cost of about a millisecond) and wherever a half-column fits one workgroup; else
    /// [`MarchShape::OneColumn`].
    Auto,
    /// One dispatch per column and half, the half's rows spread over its workgroups: the
    /// parallelism a single solve has on a GPU with many cores.
    OneColumn,
    /// Several consecutive columns of a half per dispatch: one workgroup per instance walks
    /// them, its invocations meeting at a barrier after every column.
    SeveralColumns,
}

impl MarchShape {
    /// `PHASEDP_GPU_MARCH` (`auto`, `one-column` or `several-columns`), [`MarchShape::Auto`]
    /// when unset.
    pub fn from_env() -> Result<MarchShape> {
        match std::env::var("PHASEDP_GPU_MARCH").as_deref().map(str::trim) {
            Err(_) | Ok("") | Ok("auto") => Ok(MarchShape::Auto),
            Ok("one-column") => Ok(MarchShape::OneColumn),
            Ok("several-columns") => Ok(MarchShape::SeveralColumns),
            Ok(other) => Err(Error::InvalidOption {
                option: "PHASEDP_GPU_MARCH".into(),
                value: other.into(),
                allowed: "auto, one-column or several-columns".into(),
            }),
        }
    }
}

/// Which adapters [`GpuContext::new`] accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// Hardware GPUs only (not software rasterisers such as llvmpipe).
    Hardware,
    /// Any adapter, hardware preferred.
    Any,
}

impl GpuContext {
    /// Finds an adapter (honouring `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`) and builds the context;
    /// `Ok(None)` when no acceptable adapter exists.
    pub fn new(choice: AdapterChoice) -> Result<Option<GpuContext>> {
        // GL is left out unless WGPU_BACKEND asks for it: its compute support is partial, and
        // probing EGL on a headless machine prints noise.
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        descriptor.backends = backends;
        let instance = wgpu::Instance::new(descriptor);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
        if let Ok(wanted) = std::env::var("WGPU_ADAPTER_NAME") {
            let wanted = wanted.to_lowercase();
            adapters.retain(|a| a.get_info().name.to_lowercase().contains(&wanted));
        }
        adapters.retain(|a| {
            let info = a.get_info();
            let compute = a
                .get_downlevel_capabilities()
                .flags
                .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
            compute && (choice == AdapterChoice::Any || is_hardware(info.device_type))
        });
        adapters.sort_by_key(|a| rank(a.get_info().device_type));
        let Some(adapter) = adapters.into_iter().next() else {
            return Ok(None);
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("phasedp"),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("cannot open device on adapter {}: {e}", info.name)))?;
        log::info!(
            "GPU adapter: {} ({:?}, {:?})",
            info.name,
            info.backend,
            info.device_type
        );
        GpuContext::from_device(device, queue, info, limits).map(Some)
    }

    /// The seam for tests and embedders: builds the pipelines on a given device.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        limits: wgpu::Limits,
    ) -> Result<GpuContext> {
        let uncaptured = std::sync::Arc::new(std::sync::Mutex::new(None::<String>));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(std::sync::Arc::new(move |e: wgpu::Error| {
            if let Ok(mut first) = sink.lock() {
                first.get_or_insert_with(|| one_line(&e.to_string()));
            }
        }));
        let wg_size = if info.device_type == wgpu::DeviceType::Cpu {
            SOFTWARE_WG_SIZE
        } else {
            WG_SIZE
        };
        let mut pipelines = HashMap::new();
        for stage in stages::ALL {
            pipelines.insert(stage.name, build_pipeline(&device, stage, wg_size)?);
        }
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            wg_size,
            fallback_to_cpu: false,
            march_shape: MarchShape::from_env()?,
            march_run_columns: None,
            uncaptured,
            pipelines,
        })
    }

    /// The pipeline of a stage.
    pub fn pipeline(&self, stage: &Stage) -> &StagePipeline {
        &self.pipelines[stage.name]
    }

    /// Whether this device's march dispatches several columns at a time (see [`MarchShape`]),
    /// for a half-column of `rows` rows.
    pub fn march_several_columns(&self, rows: u32) -> bool {
        match self.march_shape {
            MarchShape::OneColumn => false,
            MarchShape::SeveralColumns => true,
            MarchShape::Auto => {
                self.info.device_type == wgpu::DeviceType::Cpu || rows <= self.wg_size
            }
        }
    }

    /// The most bytes one storage binding (and one buffer) may hold on this device, or fewer
    /// where the environment variable `PHASEDP_GPU_MAX_BINDING` (bytes) says so (to exercise the
    /// split and the refusal on a small device).
    pub fn max_binding_bytes(&self) -> u64 {
        let device = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        forced_max_binding().map_or(device, |forced| forced.min(device))
    }

    /// Blocks until the queue is idle; a driver error reported meanwhile becomes [`Error::Gpu`].
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| self.error(&format!("waiting for the device failed: {e}")))?;
        self.check()
    }

    /// [`Error::Gpu`] naming the adapter.
    pub fn error(&self, what: &str) -> Error {
        Error::Gpu(format!("{} (adapter {})", one_line(what), self.info.name))
    }

    /// Fails with the first error the driver reported outside an error scope, if any.
    pub fn check(&self) -> Result<()> {
        let first = self.uncaptured.lock().ok().and_then(|mut e| e.take());
        match first {
            Some(e) => Err(self.error(&e)),
            None => Ok(()),
        }
    }

    /// Runs `f` inside error scopes for out-of-memory and validation errors, so an allocation
    /// or a dispatch the device refuses becomes [`Error::Gpu`] instead of a panic.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let memory = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let invalid = pollster::block_on(validation.pop());
        let oom = pollster::block_on(memory.pop());
        if let Some(e) = oom {
            return Err(self.error(&format!("{what}: out of device memory: {e}")));
        }
        if let Some(e) = invalid {
            return Err(self.error(&format!("{what}: {e}")));
        }
        self.check()?;
        out
    }
}

/// `PHASEDP_GPU_MAX_BINDING`, bytes, when set to a whole number.
pub fn forced_max_binding() -> Option<u64> {
    std::env::var("PHASEDP_GPU_MAX_BINDING")
        .ok()
        .and_then(|v| v.trim().parse().ok())
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn is_hardware(t: wgpu::DeviceType) -> bool {
    matches!(
        t,
        wgpu::DeviceType::DiscreteGpu
            | wgpu::DeviceType::IntegratedGpu
            | wgpu::DeviceType::VirtualGpu
    )
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn build_pipeline(device: &wgpu::Device, stage: &Stage, wg_size: u32) -> Result<StagePipeline> {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = stage
        .bindings
        .iter()
        .enumerate()
        .map(|(k, b)| wgpu::BindGroupLayoutEntry {
            binding: k as u32,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match b.access {
                    Access::Uniform => wgpu::BufferBindingType::Uniform,
                    Access::ReadOnly | Access::ReadOnlyPerDispatch => {
                        wgpu::BufferBindingType::Storage { read_only: true }
                    }
                    Access::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                },
                has_dynamic_offset: b.access == Access::ReadOnlyPerDispatch,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(stage.name),
        entries: &entries,
    });
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(stage.name),
        source: wgpu::ShaderSource::Wgsl(stage.module_source().into()),
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(stage.name),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(stage.name),
        layout: Some(&pipeline_layout),
        module: &module,
        entry_point: Some(stage.entry_point),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &[("WG_SIZE", wg_size as f64)],
            zero_initialize_workgroup_memory: false,
        },
        cache: None,
    });
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(Error::Gpu(format!(
            "stage {} does not compile: {e}",
            stage.name
        )));
    }
    Ok(StagePipeline {
        stage: *stage,
        pipeline,
        layout,
    })
}
