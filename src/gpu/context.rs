//! The one GPU context of a process: adapter choice, device, queue and a few helpers.
//!
//! Adapter choice: the best hardware adapter (discrete, then integrated), else a CPU adapter
//! (lavapipe on Vulkan first, then llvmpipe on GL). `WGPU_BACKEND` restricts the backends
//! searched, and `WGPU_ADAPTER_NAME` or `--adapter` pick the first adapter whose name contains
//! that text (case-insensitive). Work takes `&GpuContext`; nothing else creates a device.
//!
//! On a machine without a desktop session `main` first calls [`headless_runtime_dir`], so that
//! Mesa's drivers find a runtime directory and print nothing.

use std::fmt;

/// What went wrong on the GPU side: no device, or a failed wait, map or oversized binding.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU or software adapter found (backends searched: {backends}); install Mesa's Vulkan driver (mesa-vulkan-drivers) or set WGPU_BACKEND=gl"
    )]
    NoAdapter { backends: String },
    #[error("no adapter matches '{wanted}'; available: {available}")]
    NoMatch { wanted: String, available: String },
    #[error("could not open a device on '{adapter}': {source}")]
    Device {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    #[error("GPU wait failed: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("GPU buffer map failed: {0}")]
    Map(#[from] wgpu::BufferAsyncError),
    #[error("GPU buffer view failed: {0}")]
    MapRange(String),
    #[error("{what} needs {bytes} bytes, over the adapter's {limit}-byte storage binding limit; use smaller batches")]
    TooLarge { what: &'static str, bytes: u64, limit: u64 },
    #[error("WGPU_BACKEND='{value}': '{bad}' is not a backend; use a comma list of {VALID_BACKENDS}")]
    BadBackend { value: String, bad: String },
}

/// The values `WGPU_BACKEND` takes (wgpu's names; aliases in parentheses).
pub const VALID_BACKENDS: &str = "vulkan (vk), gl (gles, opengl), metal (mtl), dx12 (d3d12)";

/// `WGPU_BACKEND` parsed as wgpu reads it, but an unknown name is an error rather than ignored.
fn backends_from_env() -> Result<Option<wgpu::Backends>, GpuError> {
    let Ok(value) = std::env::var("WGPU_BACKEND") else { return Ok(None) };
    let mut backends = wgpu::Backends::empty();
    for name in value.split(',').map(|n| n.trim().to_lowercase()) {
        backends |= match name.as_str() {
            "vulkan" | "vk" => wgpu::Backends::VULKAN,
            "gl" | "gles" | "opengl" => wgpu::Backends::GL,
            "metal" | "mtl" => wgpu::Backends::METAL,
            "dx12" | "d3d12" => wgpu::Backends::DX12,
            "webgpu" => wgpu::Backends::BROWSER_WEBGPU,
            "noop" => wgpu::Backends::NOOP,
            _ => return Err(GpuError::BadBackend { value: value.clone(), bad: name }),
        };
    }
    Ok(Some(backends))
}

/// Where `XDG_RUNTIME_DIR` is unset (or not an absolute path, which the Wayland client rejects
/// too), points it at a private directory, `$TMPDIR/feasibleflow-runtime-UID` (mode 0700, owned
/// by this user; left alone if someone else's), before any instance is created. Mesa's Vulkan
/// and EGL drivers probe for a Wayland display through it and otherwise print `error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment.`, which reads like this tool's own
/// errors. Call first thing in `main`, while the process has one thread: changing the
/// environment is only sound then.
pub fn headless_runtime_dir() {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_absolute()) {
            return;
        }
        let Ok(uid) = std::fs::metadata("/proc/self").map(|m| m.uid()) else { return };
        let dir = std::env::temp_dir().join(format!("feasibleflow-runtime-{uid}"));
        let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
        let private = std::fs::symlink_metadata(&dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
        if private && dir.is_absolute() {
            // SAFETY: called from `main` before any other thread exists (see above), so nothing
            // reads the environment concurrently.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
        }
    }
}

/// Adapter preference, from the command line or the environment.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    /// Case-insensitive substring of the adapter name; `None` picks automatically.
    pub name: Option<String>,
}

impl AdapterRequest {
    /// `--adapter` wins over `WGPU_ADAPTER_NAME`.
    pub fn from_cli(name: Option<&str>) -> Self {
        let name = name
            .map(str::to_owned)
            .or_else(|| std::env::var("WGPU_ADAPTER_NAME").ok())
            .filter(|s| !s.trim().is_empty());
        Self { name }
    }
}

/// One adapter as `feasibleflow info` shows it.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: wgpu::Backend,
    pub device_type: wgpu::DeviceType,
    pub driver: String,
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({:?}, {:?}", self.name, self.backend, self.device_type)?;
        if !self.driver.is_empty() {
            write!(f, ", {}", self.driver)?;
        }
        write!(f, ")")
    }
}

fn summary(a: &wgpu::Adapter) -> AdapterSummary {
    let i = a.get_info();
    AdapterSummary {
        name: i.name,
        backend: i.backend,
        device_type: i.device_type,
        driver: [i.driver, i.driver_info].into_iter().filter(|s| !s.is_empty()).collect::<Vec<_>>().join(" "),
    }
}

/// Lower is better: hardware first, Vulkan before GL among equals.
fn rank(s: &AdapterSummary) -> (u8, u8) {
    let kind = match s.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    let backend = match s.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Gl => 1,
        _ => 2,
    };
    (kind, backend)
}

fn instance(backends: Option<wgpu::Backends>) -> Result<wgpu::Instance, GpuError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    match backends_from_env()? {
        Some(b) => desc.backends = b,
        None => {
            if let Some(b) = backends {
                desc.backends = b;
            }
        }
    }
    // Validation layers slow software adapters several-fold and are not installed on CI.
    desc.flags = wgpu::InstanceFlags::empty();
    Ok(wgpu::Instance::new(desc))
}

/// Adapters, native APIs first; GL (whose EGL probing is slow and noisy) only when they have none
/// or `WGPU_BACKEND` asks for it.
fn adapters() -> Result<Vec<wgpu::Adapter>, GpuError> {
    let native = wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12;
    let found = pollster::block_on(instance(Some(native))?.enumerate_adapters(wgpu::Backends::all()));
    if !found.is_empty() {
        return Ok(found);
    }
    Ok(pollster::block_on(instance(Some(wgpu::Backends::GL))?.enumerate_adapters(wgpu::Backends::all())))
}

/// All adapters every backend sees, best first.
pub fn list_adapters() -> Result<Vec<AdapterSummary>, GpuError> {
    let all = wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12 | wgpu::Backends::GL;
    let mut v: Vec<_> = pollster::block_on(instance(Some(all))?.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(summary)
        .collect();
    v.sort_by_key(rank);
    Ok(v)
}

/// Device, queue and the adapter they came from.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: AdapterSummary,
    pub limits: wgpu::Limits,
    /// The subgroup size when the device has subgroup operations and every subgroup has the
    /// same size (lavapipe: the SIMD width, 8 lanes on 256-bit SIMD); kernels may rely on it.
    pub subgroup_size: Option<u32>,
}

impl GpuContext {
    /// Opens the preferred adapter (see the module docs).
    pub fn new(req: &AdapterRequest) -> Result<Self, GpuError> {
        let mut adapters = adapters()?;
        if adapters.is_empty() {
            let backends = std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "vulkan, gl".into());
            return Err(GpuError::NoAdapter { backends });
        }
        adapters.sort_by_key(|a| rank(&summary(a)));
        let chosen = match &req.name {
            None => adapters.swap_remove(0),
            Some(want) => {
                let w = want.to_lowercase();
                match adapters.iter().position(|a| a.get_info().name.to_lowercase().contains(&w)) {
                    Some(i) => adapters.swap_remove(i),
                    None => {
                        let available = adapters.iter().map(|a| a.get_info().name).collect::<Vec<_>>().join(", ");
                        return Err(GpuError::NoMatch { wanted: want.clone(), available });
                    }
                }
            }
        };
        let info = summary(&chosen);
        // Ask for what the adapter has: scene batches want large storage buffers.
        let limits = chosen.limits();
        // Subgroups let the CPU-adapter nn kernels share loads across SIMD lanes.
        let features = chosen.features() & wgpu::Features::SUBGROUP;
        let raw = chosen.get_info();
        let subgroup_size = (features.contains(wgpu::Features::SUBGROUP)
            && raw.subgroup_min_size == raw.subgroup_max_size)
            .then_some(raw.subgroup_min_size);
        let desc = wgpu::DeviceDescriptor {
            label: Some("feasibleflow"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(chosen.request_device(&desc))
            .map_err(|source| GpuError::Device { adapter: info.name.clone(), source })?;
        Ok(Self { device, queue, adapter: info, limits, subgroup_size })
    }

    /// The limits `info` shows, one `name: value` line each.
    pub fn limit_lines(&self) -> Vec<String> {
        let l = &self.limits;
        vec![
            format!("max_storage_buffer_binding_size: {}", l.max_storage_buffer_binding_size),
            format!("max_buffer_size: {}", l.max_buffer_size),
            format!("max_compute_workgroup_size_x: {}", l.max_compute_workgroup_size_x),
            format!("max_compute_invocations_per_workgroup: {}", l.max_compute_invocations_per_workgroup),
            format!("max_compute_workgroups_per_dimension: {}", l.max_compute_workgroups_per_dimension),
            format!("max_compute_workgroup_storage_size: {}", l.max_compute_workgroup_storage_size),
            format!("max_storage_buffers_per_shader_stage: {}", l.max_storage_buffers_per_shader_stage),
        ]
    }

    /// Blocks until all submitted work is done.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device.poll(wgpu::PollType::wait_indefinitely())?;
        Ok(())
    }

    /// A storage buffer holding `data` (read-only in shaders unless `writable`).
    pub fn storage_buffer<T: bytemuck::Pod>(&self, label: &str, data: &[T], writable: bool) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        let mut usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        if writable {
            usage |= wgpu::BufferUsages::COPY_SRC;
        }
        // Zero-sized bindings are invalid: keep at least one element of the largest struct.
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let padded;
        let contents = if bytes.len() < 64 {
            padded = {
                let mut p = bytes.to_vec();
                p.resize(64, 0);
                p
            };
            &padded[..]
        } else {
            bytes
        };
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
    }

    /// An uninitialised storage buffer of `len` elements of `T` that can be read back.
    pub fn output_buffer<T: bytemuck::Pod>(&self, label: &str, len: usize) -> wgpu::Buffer {
        let size = ((len * std::mem::size_of::<T>()).max(16) as u64).next_multiple_of(4);
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// A uniform buffer holding one `T`.
    pub fn uniform_buffer<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        })
    }

    /// Copies the first `len` elements of `src` back to the host (one submit and one wait).
    pub fn read_buffer<T: bytemuck::Pod>(&self, src: &wgpu::Buffer, len: usize) -> Result<Vec<T>, GpuError> {
        let size = (len * std::mem::size_of::<T>()) as u64;
        if size == 0 {
            return Ok(Vec::new());
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        self.map_and_read(&staging, size, len)
    }

    /// Maps the first `size` bytes of `staging` and copies out `len` elements.
    pub(crate) fn map_and_read<T: bytemuck::Pod>(
        &self,
        staging: &wgpu::Buffer,
        size: u64,
        len: usize,
    ) -> Result<Vec<T>, GpuError> {
        let slice = staging.slice(..size);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv().expect("map callback runs during wait")?;
        let view = slice.get_mapped_range().map_err(|e| GpuError::MapRange(e.to_string()))?;
        let out = bytemuck::cast_slice::<u8, T>(&view[..]).to_vec();
        drop(view);
        staging.unmap();
        debug_assert_eq!(out.len(), len);
        Ok(out)
    }
}
