//! `Gpu`: one adapter, its device and queue, the pipeline cache, and the
//! conversion of wgpu's error reporting into `Error` values.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::adapter::{self, AdapterChoice};
use crate::gpu::counters;
use crate::gpu::kernel::{Kernel, KernelDesc, KernelKey};

/// Features we use when the adapter offers them; none is required.
const WANTED_FEATURES: wgpu::Features = wgpu::Features::TIMESTAMP_QUERY
    .union(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS)
    .union(wgpu::Features::SUBGROUP);

pub struct Gpu {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    adapter: wgpu::Adapter,
    choice: AdapterChoice,
    kernels: Mutex<HashMap<KernelKey, Arc<Kernel>>>,
    /// Errors raised outside any error scope; reported by the next `wait`.
    uncaptured: Arc<Mutex<Vec<String>>>,
    /// A small zeroed buffer bound where a kernel's optional input is absent.
    pub(crate) placeholder: wgpu::Buffer,
}

impl Gpu {
    /// Opens the adapter named by `AVOID_ADAPTER` (default `auto`).
    pub fn from_env() -> Result<Self> {
        Self::new(AdapterChoice::from_env()?)
    }

    pub fn new(choice: AdapterChoice) -> Result<Self> {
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
            device,
            queue,
            adapter,
            choice,
            kernels: Mutex::default(),
            uncaptured,
            placeholder,
        })
    }

    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    pub fn adapter(&self) -> &wgpu::Adapter {
        &self.adapter
    }

    pub fn adapter_info(&self) -> wgpu::AdapterInfo {
        self.adapter.get_info()
    }

    /// The choice this device was opened with.
    pub fn choice(&self) -> AdapterChoice {
        self.choice
    }

    pub fn is_software(&self) -> bool {
        self.adapter_info().device_type == wgpu::DeviceType::Cpu
    }

    pub fn features(&self) -> wgpu::Features {
        self.device.features()
    }

    pub fn limits(&self) -> wgpu::Limits {
        self.device.limits()
    }

    pub fn has_timestamps(&self) -> bool {
        self.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Runs `f` inside validation and out-of-memory error scopes, so a wgpu
    /// error from anything `f` creates or records comes back as an `Error`.
    pub fn scoped<T>(&self, context: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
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
    ) -> Result<wgpu::SubmissionIndex> {
        let index = self.scoped(context, || self.queue.submit(buffers))?;
        counters::add_submit();
        Ok(index)
    }

    /// Blocks until `index` has finished, reporting any error the device raised
    /// outside an error scope meanwhile.
    pub fn wait(&self, index: wgpu::SubmissionIndex) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| Error::Device(e.to_string()))?;
        self.take_uncaptured()
    }

    fn take_uncaptured(&self) -> Result<()> {
        let mut errors = self.uncaptured.lock().expect("error sink poisoned");
        if errors.is_empty() {
            Ok(())
        } else {
            Err(Error::Device(std::mem::take(&mut *errors).join("; ")))
        }
    }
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
