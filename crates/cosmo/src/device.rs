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
//! (a software driver such as Mesa's lavapipe, which wgpu never picks by
//! itself), and the same for `wgpu` (Vulkan, Metal or DX12, whichever the
//! machine has). `vulkan` alone is wgpu's pick, a high-power GPU first, or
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
                    torch::open(t).map(opened::keep).map_err(err)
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

/// The devices opened beyond the host's, for [`settle`].
#[cfg(any(feature = "gpu", feature = "torch"))]
mod opened {
    use std::sync::Mutex;

    use burn::prelude::Device;

    static OPENED: Mutex<Vec<Device>> = Mutex::new(Vec::new());

    pub(super) fn keep(device: Device) -> Device {
        let mut all = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        if !all.contains(&device) {
            all.push(device.clone());
        }
        device
    }

    pub(super) fn settle() {
        let all = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        for d in all.iter() {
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

    pub(super) fn open(spec: DeviceSpec) -> Result<Device, String> {
        let kind = |a: Adapter| match a {
            Adapter::Default => WgpuDeviceKind::DefaultDevice,
            Adapter::Discrete(n) => WgpuDeviceKind::DiscreteGpu(n),
            Adapter::Cpu => WgpuDeviceKind::Cpu,
        };
        // Pinned to Vulkan, with the shader compiler the build has (WGSL
        // through naga; cubecl's SPIR-V with `gpu-spirv`).
        let (device, api) = match spec {
            DeviceSpec::Vulkan(a) => (
                Device::new(WgpuDevice::new(kind(a)).on(WgpuBackend::Vulkan)),
                "vulkan",
            ),
            DeviceSpec::Wgpu(a) => (
                Device::new(WgpuDevice::new(kind(a)).on(WgpuBackend::Auto)),
                "wgpu",
            ),
            other => unreachable!("{other} is not a wgpu device"),
        };
        super::checked::probed(
            device,
            &format!(
                "check `vulkaninfo --summary` (Debian: vulkan-tools), that libvulkan1 and a \
                 driver are installed, and for a software driver name it: {api}:cpu"
            ),
        )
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
}
