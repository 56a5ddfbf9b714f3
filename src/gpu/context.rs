//! `Gpu`: the device everything runs on — a wgpu adapter with its device and
//! queue, or the host (the CPU itself) — with the kernel cache, and the
//! conversion of wgpu's error reporting into `Error` values.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::adapter::{self, AdapterChoice};
use crate::gpu::buffer::Buffer;
use crate::gpu::counters;
use crate::gpu::host::{self, HostBuffer};
use crate::gpu::kernel::{Kernel, KernelDesc, KernelKey};
use crate::gpu::twin::TwinCheck;

/// Features we use when the adapter offers them; none is required.
const WANTED_FEATURES: wgpu::Features = wgpu::Features::TIMESTAMP_QUERY
    .union(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS)
    .union(wgpu::Features::SUBGROUP);

pub struct Gpu {
    backend: Backend,
    choice: AdapterChoice,
    kernels: Mutex<HashMap<KernelKey, Arc<Kernel>>>,
    /// A small zeroed buffer bound where a kernel's optional input is absent.
    pub(crate) placeholder: Buffer,
    /// The twin check in progress, if any (`twin.rs`).
    twin: Mutex<Option<TwinCheck>>,
}

enum Backend {
    Wgpu(WgpuDevice),
    Host,
}

/// The wgpu side of a device.
pub(crate) struct WgpuDevice {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    adapter: wgpu::Adapter,
    /// Errors raised outside any error scope; reported by the next `wait`.
    uncaptured: Arc<Mutex<Vec<String>>>,
}

/// What a submit returns: the wgpu submission to wait on (the host runs at once).
pub struct Submission(pub(crate) Option<wgpu::SubmissionIndex>);

impl Gpu {
    /// Opens the adapter named by `AVOID_ADAPTER` (default `auto`).
    pub fn from_env() -> Result<Self> {
        Self::new(AdapterChoice::from_env()?)
    }

    /// Opens `choice`: `cpu` is the host device; `auto` a hardware GPU, else
    /// the host; `gpu` and `software` a wgpu adapter of that kind.
    pub fn new(choice: AdapterChoice) -> Result<Self> {
        match choice {
            AdapterChoice::Cpu => Ok(Self::host()),
            // The fastest thing on the machine: a hardware GPU, else the host
            // (lavapipe runs the same work 10–20× slower than the host kernels).
            AdapterChoice::Auto => match Self::open_wgpu(AdapterChoice::Gpu) {
                Ok(g) => Ok(Gpu { choice, ..g }),
                Err(Error::NoAdapter { .. }) => Ok(Gpu {
                    choice,
                    ..Self::host()
                }),
                Err(e) => Err(e),
            },
            AdapterChoice::Gpu | AdapterChoice::Software => Self::open_wgpu(choice),
        }
    }

    /// The host device: every kernel's host implementation, on this CPU.
    pub fn host() -> Self {
        Gpu {
            backend: Backend::Host,
            choice: AdapterChoice::Cpu,
            kernels: Mutex::default(),
            placeholder: Buffer::Host(Arc::new(HostBuffer::zeroed(16))),
            twin: Mutex::default(),
        }
    }

    fn open_wgpu(choice: AdapterChoice) -> Result<Self> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: adapter::backends_for(choice),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = adapter::select(&instance, choice)?;
        let required_features = adapter.features() & WANTED_FEATURES;
        // Everything the adapter offers: the default limits cap storage bindings at 128 MiB.
        let required_limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("avoid-everything"),
            required_features,
            required_limits,
            ..Default::default()
        }))
        .map_err(|e| Error::RequestDevice {
            adapter: adapter::describe(&adapter.get_info()),
            message: e.to_string(),
        })?;

        let uncaptured: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));

        let placeholder = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("placeholder"),
            size: 16,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });

        Ok(Gpu {
            backend: Backend::Wgpu(WgpuDevice {
                device,
                queue,
                adapter,
                uncaptured,
            }),
            choice,
            kernels: Mutex::default(),
            placeholder: Buffer::Wgpu(placeholder),
            twin: Mutex::default(),
        })
    }

    /// From now on every dispatch also runs on its host twin and is compared
    /// (`twin.rs`); an error on the host device, which has nothing to compare.
    pub fn start_twin_check(&self) -> Result<()> {
        if self.is_host() {
            return Err(Error::invalid(
                "twin check",
                "the host device runs the twins themselves: choose a wgpu adapter (--adapter gpu or software)",
            ));
        }
        *self.twin.lock().unwrap_or_else(|e| e.into_inner()) = Some(TwinCheck::default());
        Ok(())
    }

    /// Ends the twin check and returns what it found.
    pub fn finish_twin_check(&self) -> Option<TwinCheck> {
        self.twin.lock().unwrap_or_else(|e| e.into_inner()).take()
    }

    pub(crate) fn twin_check_on(&self) -> bool {
        self.twin
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_some()
    }

    pub(crate) fn with_twin_check(&self, f: impl FnOnce(&mut TwinCheck)) {
        if let Some(c) = self.twin.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
            f(c);
        }
    }

    /// The wgpu device, queue and adapter; `None` on the host.
    pub(crate) fn wgpu(&self) -> Option<&WgpuDevice> {
        match &self.backend {
            Backend::Wgpu(w) => Some(w),
            Backend::Host => None,
        }
    }

    /// Whether this is the host device (kernels run as native Rust on the CPU).
    pub fn is_host(&self) -> bool {
        matches!(self.backend, Backend::Host)
    }

    /// The wgpu device (`None` on the host).
    pub fn device(&self) -> Option<&wgpu::Device> {
        self.wgpu().map(|w| &w.device)
    }

    /// The wgpu adapter (`None` on the host).
    pub fn adapter(&self) -> Option<&wgpu::Adapter> {
        self.wgpu().map(|w| &w.adapter)
    }

    /// The adapter's description; on the host, a CPU "adapter" naming the thread count.
    pub fn adapter_info(&self) -> wgpu::AdapterInfo {
        match self.wgpu() {
            Some(w) => w.adapter.get_info(),
            None => {
                let mut info = wgpu::AdapterInfo::new(wgpu::DeviceType::Cpu, wgpu::Backend::Noop);
                info.name = format!("host CPU ({} threads)", host::threads());
                info.driver = "avoid-everything host kernels".into();
                info.driver_info = format!("rayon, {} threads", host::threads());
                info
            }
        }
    }

    /// The choice this device was opened with.
    pub fn choice(&self) -> AdapterChoice {
        self.choice
    }

    /// True unless this is a hardware GPU (lavapipe and the host run on the CPU).
    pub fn is_software(&self) -> bool {
        self.adapter_info().device_type == wgpu::DeviceType::Cpu
    }

    pub fn features(&self) -> wgpu::Features {
        match self.wgpu() {
            Some(w) => w.device.features(),
            None => wgpu::Features::TIMESTAMP_QUERY,
        }
    }

    /// The device's limits; on the host, wgpu's defaults with buffers as large
    /// as the kernels' u32 indexing allows (so code that splits work by the
    /// limits splits nothing).
    pub fn limits(&self) -> wgpu::Limits {
        match self.wgpu() {
            Some(w) => w.device.limits(),
            None => wgpu::Limits {
                max_storage_buffer_binding_size: (1 << 31) - 16,
                max_buffer_size: (1 << 31) - 16,
                max_compute_workgroups_per_dimension: 65535,
                ..wgpu::Limits::default()
            },
        }
    }

    /// Whether dispatches can be timed (timestamp queries; wall clock on the host).
    pub fn has_timestamps(&self) -> bool {
        self.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Writes `bytes` into `buffer` at byte `offset`: queued before the next
    /// submit on wgpu, at once on the host (nothing runs between submits there).
    pub(crate) fn write_bytes(&self, buffer: &Buffer, offset: u64, bytes: &[u8]) -> Result<()> {
        match (self.wgpu(), buffer) {
            (Some(w), Buffer::Wgpu(b)) => {
                self.scoped("write_buffer", || w.queue.write_buffer(b, offset, bytes))?
            }
            (None, Buffer::Host(h)) => h.write_bytes(offset, bytes),
            _ => return Err(foreign_buffer("write_buffer")),
        }
        counters::add_upload();
        Ok(())
    }

    /// Overwrites a uniform this device made (kernel parameters) with
    /// `value`, as `queue.write_buffer` does: a wgpu error surfaces at the next
    /// `wait`, like any error raised outside a scope.
    pub fn write_uniform<T: bytemuck::Pod>(&self, buffer: &Buffer, value: &T) {
        let bytes = bytemuck::bytes_of(value);
        match (self.wgpu(), buffer) {
            (Some(w), Buffer::Wgpu(b)) => w.queue.write_buffer(b, 0, bytes),
            (None, Buffer::Host(h)) => h.write_bytes(0, bytes),
            _ => debug_assert!(false, "write_uniform: a buffer of another device"),
        }
        counters::add_upload();
    }

    /// Runs `f` inside validation and out-of-memory error scopes, so a wgpu
    /// error from anything `f` creates or records comes back as an `Error`.
    /// On the host there is nothing to catch: `f` just runs.
    pub fn scoped<T>(&self, context: &str, f: impl FnOnce() -> T) -> Result<T> {
        let Some(w) = self.wgpu() else {
            return Ok(f());
        };
        let oom = w.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = w.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let validation = pollster::block_on(validation.pop());
        let oom = pollster::block_on(oom.pop());
        if let Some(e) = validation {
            return Err(Error::Validation {
                context: context.to_string(),
                message: error_text(&e),
            });
        }
        if oom.is_some() {
            return Err(Error::OutOfMemory {
                context: context.to_string(),
            });
        }
        Ok(out)
    }

    /// The pipeline for `desc`, compiled on first use and cached after.
    pub fn kernel(&self, desc: &KernelDesc) -> Result<Arc<Kernel>> {
        let key = desc.key();
        if let Some(k) = self
            .kernels
            .lock()
            .expect("kernel cache poisoned")
            .get(&key)
        {
            return Ok(k.clone());
        }
        let kernel = Arc::new(Kernel::compile(self, desc)?);
        self.kernels
            .lock()
            .expect("kernel cache poisoned")
            .entry(key)
            .or_insert(kernel.clone());
        Ok(kernel)
    }

    /// How many distinct pipelines have been compiled on this device.
    pub fn cached_kernels(&self) -> usize {
        self.kernels.lock().map(|k| k.len()).unwrap_or(0)
    }

    /// Submits finished command buffers (counted as one submit).
    pub(crate) fn submit_buffers(
        &self,
        context: &str,
        buffers: Vec<wgpu::CommandBuffer>,
    ) -> Result<Submission> {
        let w = self.wgpu().ok_or_else(|| foreign_buffer(context))?;
        let index = self.scoped(context, || w.queue.submit(buffers))?;
        counters::add_submit();
        Ok(Submission(Some(index)))
    }

    /// Blocks until `submission` has finished, reporting any error the device
    /// raised outside an error scope meanwhile (the host has finished already).
    pub fn wait(&self, submission: Submission) -> Result<()> {
        let (Some(w), Some(index)) = (self.wgpu(), submission.0) else {
            return Ok(());
        };
        w.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| Error::Device(e.to_string()))?;
        self.take_uncaptured()
    }

    fn take_uncaptured(&self) -> Result<()> {
        let Some(w) = self.wgpu() else {
            return Ok(());
        };
        let mut errors = w.uncaptured.lock().expect("error sink poisoned");
        if errors.is_empty() {
            Ok(())
        } else {
            Err(Error::Device(std::mem::take(&mut *errors).join("; ")))
        }
    }
}

/// A buffer of the other device kind was handed to this one.
pub(crate) fn foreign_buffer(context: &str) -> Error {
    Error::invalid(
        context.to_string(),
        "a buffer made on another device (host vs wgpu) was used on this one",
    )
}

/// The full text of a wgpu error, with its source chain (where naga puts the
/// line and column of a WGSL error).
fn error_text(e: &wgpu::Error) -> String {
    let mut text = e.to_string();
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        let s_text = s.to_string();
        if !text.contains(&s_text) {
            text.push_str(": ");
            text.push_str(&s_text);
        }
        source = s.source();
    }
    text
}
