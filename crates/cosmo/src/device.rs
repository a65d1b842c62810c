//! Which device a run computes on.
//!
//! `cpu` is burn's Flex backend with cosmo's fused CPU kernels: the default
//! and the fast path on a CPU. With the `gpu` cargo feature, `vulkan` and
//! `wgpu` are adapters of burn's CubeCL backend; there the selective scan
//! and the other fused ops (`crate::fused`) run cosmo's CubeCL kernels,
//! the matrix products burn's own. With the `torch`
//! feature, `torch` and `torch:cuda:N` are burn's LibTorch backend, PyTorch's
//! own CPU or CUDA kernels: every op of cosmo's runs there as composed
//! tensor ops, the scan as its step-by-step oracle (`crate::scan::naive`).
//!
//! Spelled `cpu`, `vulkan`, `vulkan:N` (the N-th discrete GPU), `vulkan:cpu`
//! (a software driver such as Mesa's lavapipe, only when named), and the
//! same for `wgpu` (Vulkan, DX12 or OpenGL, whichever the machine has a GPU
//! on). `vulkan` alone is the first GPU, discrete before integrated, or
//! what `CUBECL_WGPU_DEFAULT_DEVICE` names. `torch` is LibTorch on the CPU,
//! `torch:cuda:N` the N-th CUDA device (`torch:cuda` is `torch:cuda:0`).

use std::fmt;
use std::str::FromStr;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use crate::error::CosmoError;

/// Which adapter of a graphics API.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Adapter {
    /// wgpu's choice (or `CUBECL_WGPU_DEFAULT_DEVICE`).
    Default,
    /// The N-th discrete GPU.
    Discrete(usize),
    /// A CPU adapter: a software Vulkan driver (lavapipe).
    Cpu,
}

/// A device as the command line and `run.device` spell it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceSpec {
    #[default]
    Cpu,
    Vulkan(Adapter),
    Wgpu(Adapter),
    /// burn's LibTorch backend.
    Torch(TorchDevice),
}

/// Where LibTorch computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TorchDevice {
    Cpu,
    /// The N-th CUDA device.
    Cuda(usize),
}

/// What `--device` and `run.device` accept, for error messages and `--help`.
pub const SPELLINGS: &str =
    "cpu, vulkan, vulkan:N, vulkan:cpu, wgpu, wgpu:N, wgpu:cpu, torch, torch:cuda or torch:cuda:N";

impl FromStr for DeviceSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("unknown device `{s}`: expected {SPELLINGS}");
        if let Some(rest) = s.strip_prefix("torch") {
            let cuda = |n: &str| n.parse().map(|n| DeviceSpec::Torch(TorchDevice::Cuda(n)));
            return match rest {
                "" => Ok(DeviceSpec::Torch(TorchDevice::Cpu)),
                ":cuda" => Ok(DeviceSpec::Torch(TorchDevice::Cuda(0))),
                _ => rest
                    .strip_prefix(":cuda:")
                    .and_then(|n| cuda(n).ok())
                    .ok_or_else(bad),
            };
        }
        let (api, adapter) = match s.split_once(':') {
            Some((api, a)) => (api, Some(a)),
            None => (s, None),
        };
        let adapter = match adapter {
            None => Adapter::Default,
            Some("cpu") => Adapter::Cpu,
            Some(n) => Adapter::Discrete(n.parse().map_err(|_| bad())?),
        };
        match api {
            "cpu" if adapter == Adapter::Default => Ok(DeviceSpec::Cpu),
            "vulkan" => Ok(DeviceSpec::Vulkan(adapter)),
            "wgpu" => Ok(DeviceSpec::Wgpu(adapter)),
            _ => Err(bad()),
        }
    }
}

impl TryFrom<String> for DeviceSpec {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<DeviceSpec> for String {
    fn from(d: DeviceSpec) -> String {
        d.to_string()
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (api, adapter) = match self {
            DeviceSpec::Cpu => return f.write_str("cpu"),
            DeviceSpec::Torch(TorchDevice::Cpu) => return f.write_str("torch"),
            DeviceSpec::Torch(TorchDevice::Cuda(n)) => return write!(f, "torch:cuda:{n}"),
            DeviceSpec::Vulkan(a) => ("vulkan", a),
            DeviceSpec::Wgpu(a) => ("wgpu", a),
        };
        match adapter {
            Adapter::Default => f.write_str(api),
            Adapter::Discrete(n) => write!(f, "{api}:{n}"),
            Adapter::Cpu => write!(f, "{api}:cpu"),
        }
    }
}

/// The CPU device (Flex), for what always runs on the host: data
/// preparation, model initialisation (so that a seed gives the same weights
/// on every device), checkpoint files.
pub fn cpu() -> Device {
    Device::flex()
}

impl DeviceSpec {
    /// The device, checked to compute: a GPU one runs a two-element sum
    /// first, so that a missing driver or adapter is an error naming what to
    /// install, not a panic deep inside the first training step.
    pub fn open(self) -> Result<Device, CosmoError> {
        let err = |detail: String| CosmoError::Device {
            spec: self.to_string(),
            detail,
        };
        match self {
            DeviceSpec::Cpu => Ok(cpu()),
            DeviceSpec::Vulkan(_) | DeviceSpec::Wgpu(_) => {
                #[cfg(feature = "gpu")]
                {
                    gpu::open(self).map(opened::keep).map_err(err)
                }
                #[cfg(not(feature = "gpu"))]
                {
                    Err(err(
                        "this binary was built without GPU support; rebuild with \
                         `cargo build --release -p cosmo-cli --features gpu` (run time needs \
                         libvulkan.so.1 and a Vulkan driver: Debian's libvulkan1 and \
                         mesa-vulkan-drivers, or the GPU vendor's driver)"
                            .into(),
                    ))
                }
            }
            DeviceSpec::Torch(t) => {
                #[cfg(feature = "torch")]
                {
                    let what = match t {
                        TorchDevice::Cpu => "LibTorch on the CPU".to_string(),
                        TorchDevice::Cuda(n) => format!("LibTorch on CUDA device {n}"),
                    };
                    torch::open(t).map(|d| opened::keep((d, what))).map_err(err)
                }
                #[cfg(not(feature = "torch"))]
                {
                    let _ = t;
                    Err(err(
                        "this binary was built without LibTorch; rebuild with PyTorch 2.9.0 \
                         importable and `LIBTORCH_USE_PYTORCH=1 cargo build --release -p \
                         cosmo-cli --features torch` (docs/gpu.md)"
                            .into(),
                    ))
                }
            }
        }
    }

    /// [`Self::open`], then checked to compute in `precision`'s half type
    /// (an error naming the device and what it lacks).
    pub fn open_for(self, precision: crate::precision::Precision) -> Result<Device, CosmoError> {
        let device = self.open()?;
        precision
            .check(&device)
            .map_err(|detail| CosmoError::Device {
                spec: self.to_string(),
                detail,
            })?;
        Ok(device)
    }
}

/// Waits for the work queued on every device [`DeviceSpec::open`] opened
/// in this process; a binary calls it before it exits. Exiting with work
/// in flight on lavapipe can crash the process after its output is written:
/// the exit handlers tear down LLVM while the driver's threads still
/// compile shaders with it (a segfault or heap corruption in 10% to 33% of
/// exits on the 2-core machine). A no-op without the `gpu` and `torch`
/// features.
pub fn settle() {
    #[cfg(any(feature = "gpu", feature = "torch"))]
    opened::settle();
}

/// What `device` is, for reports and logs: the GPU adapter as its driver
/// names it (`llvmpipe (LLVM 15.0.6, 256 bits) (software driver on the
/// CPU; llvmpipe Mesa 22.3.6 (LLVM 15.0.6); Vulkan)`), LibTorch's device,
/// or the CPU's model and the backend's threads.
pub fn describe(device: &Device) -> String {
    if is_cpu(device) {
        let n = rayon::current_num_threads();
        return format!(
            "CPU: {} ({n} thread{})",
            cpu_model().unwrap_or_else(|| std::env::consts::ARCH.to_string()),
            if n == 1 { "" } else { "s" }
        );
    }
    #[cfg(any(feature = "gpu", feature = "torch"))]
    if let Some(what) = opened::described(device) {
        return what;
    }
    format!("{device:?}")
}

/// The first `model name` of /proc/cpuinfo (Linux on x86 and most Arm).
fn cpu_model() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    info.lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim() == "model name")
        .map(|(_, v)| v.trim().to_string())
}

/// The devices opened beyond the host's, with what each is, for [`settle`]
/// and [`describe`].
#[cfg(any(feature = "gpu", feature = "torch"))]
mod opened {
    use std::sync::Mutex;

    use burn::prelude::Device;

    static OPENED: Mutex<Vec<(Device, String)>> = Mutex::new(Vec::new());

    pub(super) fn keep((device, what): (Device, String)) -> Device {
        let mut all = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        if !all.iter().any(|(d, _)| *d == device) {
            all.push((device.clone(), what));
        }
        device
    }

    pub(super) fn described(device: &Device) -> Option<String> {
        let all = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        all.iter()
            .find(|(d, _)| d == device)
            .map(|(_, w)| w.clone())
    }

    pub(super) fn settle() {
        let all = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        for (d, _) in all.iter() {
            // An error here is one the command already met or reported;
            // what matters at exit is that nothing is still running.
            let _ = d.sync();
        }
    }
}

/// Whether `device` is the CPU backend (Flex), where threads side by side
/// and the inference linear pay. Without the `gpu` and `torch` features Flex
/// is the only backend compiled in.
#[inline]
pub fn is_cpu(device: &Device) -> bool {
    #[cfg(any(feature = "gpu", feature = "torch"))]
    {
        matches!(
            device.as_dispatch().clone().inner(),
            burn::backend::DispatchDevice::Flex(_)
        )
    }
    #[cfg(not(any(feature = "gpu", feature = "torch")))]
    {
        let _ = device;
        true
    }
}

/// Whether `device` is LibTorch's, which has none of cosmo's kernels: there
/// every op is composed.
#[inline]
pub fn is_torch(device: &Device) -> bool {
    #[cfg(feature = "torch")]
    {
        matches!(
            device.as_dispatch().clone().inner(),
            burn::backend::DispatchDevice::LibTorch(_)
        )
    }
    #[cfg(not(feature = "torch"))]
    {
        let _ = device;
        false
    }
}

/// Opening a device that is not the host's: a first computation, its panic
/// (burn's backends open devices lazily and panic when there is none) made
/// an error.
#[cfg(any(feature = "gpu", feature = "torch"))]
mod checked {
    use std::cell::Cell;
    use std::sync::Once;

    use burn::prelude::{Device, Tensor};

    thread_local!(static QUIET: Cell<bool> = const { Cell::new(false) });

    /// `f`, a panic in it caught and not reported on stderr. The panic hook
    /// is process-wide: it is wrapped once, and stays silent only on this
    /// thread while `f` runs, so other threads' panics still print.
    fn quietly<R>(f: impl FnOnce() -> R + std::panic::UnwindSafe) -> std::thread::Result<R> {
        static WRAP: Once = Once::new();
        WRAP.call_once(|| {
            let report = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !QUIET.with(Cell::get) {
                    report(info)
                }
            }));
        });
        QUIET.with(|q| q.set(true));
        let r = std::panic::catch_unwind(f);
        QUIET.with(|q| q.set(false));
        r
    }

    /// `device` once it has computed 1 + 2; else an error, the panic's
    /// reason followed by `hint`.
    pub(super) fn probed(device: Device, hint: &str) -> Result<Device, String> {
        let probe = quietly(|| {
            Tensor::<1>::from_floats([1.0, 2.0], &device)
                .sum()
                .into_scalar::<f32>()
        });
        match probe {
            Ok(s) if s == 3.0 => Ok(device),
            Ok(s) => Err(format!("the device computed 1 + 2 = {s}")),
            Err(p) => {
                let why = p
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| p.downcast_ref::<&str>().copied())
                    .unwrap_or("no reason given");
                // LibTorch's errors carry a C++ backtrace after their first
                // line (escaped when the panic printed the error with `{:?}`).
                let why = why.lines().next().unwrap_or(why);
                let why = why.split("\\n").next().unwrap_or(why);
                Err(format!("no such device ({why}); {hint}"))
            }
        }
    }
}

#[cfg(feature = "gpu")]
mod gpu {
    use super::{Adapter, DeviceSpec};
    use burn::backend::{WgpuBackend, WgpuDevice, WgpuDeviceKind};
    use burn::prelude::Device;
    use cubecl::wgpu::{wgpu, AutoGraphicsApi, GraphicsApi};
    use wgpu::DeviceType;

    /// The device `spec` names, opened, and its adapter as the driver
    /// reports it. The adapter is chosen here, from the list the graphics
    /// API gives, so that a missing one is an error naming those there are
    /// (cubecl would panic on a thread of its own), and so that `vulkan`
    /// never lands on a software driver unless `vulkan:cpu` asks for one.
    pub(super) fn open(spec: DeviceSpec) -> Result<(Device, String), String> {
        let (adapter, name, api) = match spec {
            // `wgpu`: the API cubecl settles on (the first of Vulkan, DX12
            // and OpenGL with a GPU, else the first with any adapter).
            DeviceSpec::Vulkan(a) => (a, "vulkan", wgpu::Backend::Vulkan),
            DeviceSpec::Wgpu(a) => (a, "wgpu", AutoGraphicsApi::backend()),
            other => unreachable!("{other} is not a wgpu device"),
        };
        let found = adapters(api);
        let (kind, info) = pick(adapter, name, &found)?;
        // Pinned to that API, with the shader compiler the build has (WGSL
        // through naga; cubecl's SPIR-V with `gpu-spirv`).
        let device = Device::new(WgpuDevice::new(kind).on(pinned(api)));
        let hint = "check `vulkaninfo --summary` (Debian: vulkan-tools), that libvulkan1 and a \
                    driver are installed";
        let device = super::checked::probed(device, hint)?;
        Ok((device, describe(info)))
    }

    /// The adapters of graphics API `api` on this machine. The instance is
    /// gone before the device is set up: cubecl makes its own then (inside
    /// `probed`), and the Vulkan loader crashes when instances come and go
    /// on two threads at once.
    fn adapters(api: wgpu::Backend) -> Vec<wgpu::AdapterInfo> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: api.into(),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        cubecl::future::block_on(instance.enumerate_adapters(api.into()))
            .iter()
            .map(wgpu::Adapter::get_info)
            .collect()
    }

    fn pinned(api: wgpu::Backend) -> WgpuBackend {
        match api {
            wgpu::Backend::Vulkan => WgpuBackend::Vulkan,
            wgpu::Backend::Metal => WgpuBackend::Metal,
            wgpu::Backend::Dx12 => WgpuBackend::Dx12,
            wgpu::Backend::Gl => WgpuBackend::Gl,
            _ => WgpuBackend::Auto,
        }
    }

    /// A default device is the first GPU of the first of these kinds, as
    /// wgpu's high-performance choice is; never a CPU adapter.
    const DEFAULT_ORDER: [DeviceType; 4] = [
        DeviceType::DiscreteGpu,
        DeviceType::IntegratedGpu,
        DeviceType::VirtualGpu,
        DeviceType::Other,
    ];

    /// cubecl's address of the `n`-th adapter of type `ty` (it counts each
    /// type from 0, and has one CPU adapter).
    fn kind((ty, n): (DeviceType, usize)) -> WgpuDeviceKind {
        match ty {
            DeviceType::DiscreteGpu => WgpuDeviceKind::DiscreteGpu(n),
            DeviceType::IntegratedGpu => WgpuDeviceKind::IntegratedGpu(n),
            DeviceType::VirtualGpu => WgpuDeviceKind::VirtualGpu(n),
            DeviceType::Other => WgpuDeviceKind::Other(n),
            DeviceType::Cpu => WgpuDeviceKind::Cpu,
        }
    }

    /// The adapter `adapter` names among `found` (those of graphics API
    /// `api`, spelled as `--device` spells it), and cubecl's address of it.
    pub(super) fn pick<'a>(
        adapter: Adapter,
        api: &str,
        found: &'a [wgpu::AdapterInfo],
    ) -> Result<(WgpuDeviceKind, &'a wgpu::AdapterInfo), String> {
        let nth =
            |(ty, n): (DeviceType, usize)| found.iter().filter(|a| a.device_type == ty).nth(n);
        if found.is_empty() {
            return Err(format!(
                "no adapter at all: check `vulkaninfo --summary` (Debian: vulkan-tools) and that \
                 libvulkan1 and a driver are installed (in an NVIDIA container VK_DRIVER_FILES \
                 may have to name the driver's nvidia_icd.json); for Mesa's software driver \
                 install mesa-vulkan-drivers and name it: {api}:cpu"
            ));
        }
        let listed = found.iter().map(describe).collect::<Vec<_>>().join("; ");
        let (choice, missing) = match adapter {
            Adapter::Discrete(n) => (
                Some((DeviceType::DiscreteGpu, n)),
                format!("no discrete GPU number {n} (counted from 0)"),
            ),
            Adapter::Cpu => (
                Some((DeviceType::Cpu, 0)),
                "no software driver (Debian: mesa-vulkan-drivers)".to_string(),
            ),
            Adapter::Default => match overridden()? {
                Some(choice) => (
                    Some(choice),
                    "CUBECL_WGPU_DEFAULT_DEVICE names no adapter here".to_string(),
                ),
                None => {
                    let gpu = DEFAULT_ORDER
                        .iter()
                        .map(|&ty| (ty, 0))
                        .find(|&c| nth(c).is_some());
                    let why = format!(
                        "no GPU, only a software driver, which computes on the CPU and more \
                         slowly than --device cpu; install the GPU's driver, or name the \
                         software one to use it anyway: {api}:cpu"
                    );
                    (gpu, why)
                }
            },
        };
        choice
            .and_then(|c| nth(c).map(|a| (kind(c), a)))
            .ok_or_else(|| format!("{missing}; the adapters here: {listed}"))
    }

    /// The adapter `CUBECL_WGPU_DEFAULT_DEVICE` names for a default device.
    fn overridden() -> Result<Option<(DeviceType, usize)>, String> {
        match std::env::var("CUBECL_WGPU_DEFAULT_DEVICE") {
            Ok(value) => parse_override(&value).map(Some),
            Err(_) => Ok(None),
        }
    }

    /// cubecl's spelling of an adapter: `Cpu`, `DiscreteGpu(0)`, ...
    pub(super) fn parse_override(value: &str) -> Result<(DeviceType, usize), String> {
        if value == "Cpu" {
            return Ok((DeviceType::Cpu, 0));
        }
        let indexed = ["DiscreteGpu", "IntegratedGpu", "VirtualGpu", "Other"];
        indexed
            .iter()
            .zip(DEFAULT_ORDER)
            .find_map(|(name, ty)| {
                let n = value
                    .strip_prefix(name)?
                    .strip_prefix('(')?
                    .strip_suffix(')')?;
                Some((ty, n.parse().ok()?))
            })
            .ok_or_else(|| {
                format!(
                    "CUBECL_WGPU_DEFAULT_DEVICE = `{value}`: expected Cpu, DiscreteGpu(N), \
                     IntegratedGpu(N), VirtualGpu(N) or Other(N)"
                )
            })
    }

    /// The adapter's name, then its type, driver and graphics API.
    pub(super) fn describe(a: &wgpu::AdapterInfo) -> String {
        let ty = match a.device_type {
            DeviceType::DiscreteGpu => "discrete GPU",
            DeviceType::IntegratedGpu => "integrated GPU",
            DeviceType::VirtualGpu => "virtual GPU",
            DeviceType::Cpu => "software driver on the CPU",
            DeviceType::Other => "other adapter",
        };
        let driver = [a.driver.as_str(), a.driver_info.as_str()]
            .iter()
            .filter(|s| !s.is_empty())
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        format!("{} ({ty}; {driver}; {:?})", a.name, a.backend)
    }
}

#[cfg(feature = "torch")]
mod torch {
    use super::TorchDevice;
    use burn::prelude::Device;

    // burn 0.22 marks its LibTorch backend deprecated in favour of CubeCL's;
    // it is kept here as the CUDA route for machines without Vulkan.
    #[allow(deprecated)]
    pub(super) fn open(t: TorchDevice) -> Result<Device, String> {
        let (device, hint) = match t {
            TorchDevice::Cpu => (
                Device::libtorch(),
                "the PyTorch this binary was built against must still be installed",
            ),
            TorchDevice::Cuda(n) => (
                Device::libtorch_cuda(n),
                "the PyTorch linked in must be a CUDA build (`python -c 'import torch; \
                 print(torch.cuda.device_count())'` counts the devices it sees) and the \
                 NVIDIA driver must be loaded",
            ),
        };
        super::checked::probed(device, hint)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_spelling_round_trips_and_bad_ones_name_the_choices() {
        for s in [
            "cpu",
            "vulkan",
            "vulkan:0",
            "vulkan:3",
            "vulkan:cpu",
            "wgpu",
            "wgpu:1",
            "wgpu:cpu",
            "torch",
            "torch:cuda:0",
            "torch:cuda:3",
        ] {
            let d: DeviceSpec = s.parse().unwrap();
            assert_eq!(d.to_string(), s);
        }
        assert_eq!(
            "vulkan:2".parse::<DeviceSpec>(),
            Ok(DeviceSpec::Vulkan(Adapter::Discrete(2)))
        );
        assert_eq!(
            "torch:cuda".parse::<DeviceSpec>(),
            Ok(DeviceSpec::Torch(TorchDevice::Cuda(0)))
        );
        for s in [
            "cuda",
            "cpu:0",
            "vulkan:x",
            "",
            "wgpu:-1",
            "torchx",
            "torch:",
            "torch:cpu",
            "torch:cuda:",
            "torch:cuda:x",
            "torch:cuda:1:2",
        ] {
            let e = s.parse::<DeviceSpec>().unwrap_err();
            assert!(
                e.contains(SPELLINGS) && e.contains(&format!("`{s}`")),
                "{e}"
            );
        }
    }

    #[cfg(not(feature = "gpu"))]
    #[test]
    fn a_gpu_device_without_the_feature_names_the_feature_and_packages() {
        let e = DeviceSpec::Vulkan(Adapter::Cpu)
            .open()
            .unwrap_err()
            .to_string();
        for want in ["vulkan:cpu", "--features gpu", "mesa-vulkan-drivers"] {
            assert!(e.contains(want), "{e}");
        }
        assert!(DeviceSpec::Cpu.open().is_ok());
    }

    #[cfg(not(feature = "torch"))]
    #[test]
    fn a_torch_device_without_the_feature_names_the_feature_and_pytorch() {
        let e = DeviceSpec::Torch(TorchDevice::Cuda(1))
            .open()
            .unwrap_err()
            .to_string();
        for want in [
            "torch:cuda:1",
            "--features torch",
            "LIBTORCH_USE_PYTORCH=1",
            "2.9.0",
        ] {
            assert!(e.contains(want), "{e}");
        }
    }

    /// Which adapter each spelling opens on a machine cubecl counts by type:
    /// `vulkan:N` is the N-th discrete GPU, whatever lies between;
    /// `vulkan` the first discrete, else integrated; never a CPU adapter
    /// unless named.
    #[cfg(feature = "gpu")]
    #[test]
    fn an_adapter_is_picked_by_type_and_a_missing_one_lists_those_there_are() {
        use burn::backend::WgpuDeviceKind as K;
        use cubecl::wgpu::wgpu::{AdapterInfo, Backend, DeviceType};
        let adapter = |name: &str, ty| AdapterInfo {
            name: name.into(),
            driver: "drv".into(),
            ..AdapterInfo::new(ty, Backend::Vulkan)
        };
        let machine = [
            adapter("lavapipe", DeviceType::Cpu),
            adapter("igpu", DeviceType::IntegratedGpu),
            adapter("gpu0", DeviceType::DiscreteGpu),
            adapter("gpu1", DeviceType::DiscreteGpu),
        ];
        let name = |a: Adapter, found: &[AdapterInfo]| {
            gpu::pick(a, "vulkan", found).map(|(k, info)| (format!("{k:?}"), info.name.clone()))
        };
        let want = |k: K, n: &str| Ok((format!("{k:?}"), n.to_string()));
        assert_eq!(
            name(Adapter::Default, &machine),
            want(K::DiscreteGpu(0), "gpu0")
        );
        assert_eq!(
            name(Adapter::Discrete(1), &machine),
            want(K::DiscreteGpu(1), "gpu1")
        );
        assert_eq!(name(Adapter::Cpu, &machine), want(K::Cpu, "lavapipe"));
        assert_eq!(
            name(Adapter::Default, &machine[..2]),
            want(K::IntegratedGpu(0), "igpu")
        );
        let e = name(Adapter::Discrete(2), &machine).unwrap_err();
        for needle in [
            "no discrete GPU number 2",
            "lavapipe (software driver on the CPU; drv; Vulkan)",
            "gpu1 (discrete GPU",
        ] {
            assert!(e.contains(needle), "`{needle}` not in {e}");
        }
        let e = name(Adapter::Default, &machine[..1]).unwrap_err();
        assert!(
            e.contains("no GPU, only a software driver") && e.contains("vulkan:cpu"),
            "{e}"
        );
        let e = name(Adapter::Cpu, &machine[1..]).unwrap_err();
        assert!(
            e.contains("mesa-vulkan-drivers") && e.contains("igpu"),
            "{e}"
        );
        let e = name(Adapter::Default, &[]).unwrap_err();
        assert!(
            e.contains("no adapter at all") && e.contains("libvulkan1"),
            "{e}"
        );
        assert_eq!(
            gpu::parse_override("DiscreteGpu(1)"),
            Ok((DeviceType::DiscreteGpu, 1))
        );
        assert_eq!(gpu::parse_override("Cpu"), Ok((DeviceType::Cpu, 0)));
        for bad in ["DiscreteGpu", "DiscreteGpu(x)", "cpu", ""] {
            let e = gpu::parse_override(bad).unwrap_err();
            assert!(e.contains("expected Cpu, DiscreteGpu(N)"), "{bad}: {e}");
        }
    }
}
