//! Choosing the compute device at run time.
use crate::error::{Error, Result};
use burn::tensor::{Device, DeviceConfig, FloatDType};

/// Which burn backend runs the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Pure-Rust CPU backend, `flex` (always built), with the convolution backward of
    /// [`crate::conv`].
    Cpu,
    /// NVIDIA GPUs through CUDA (cubecl; the driver and NVRTC are loaded at run time, CUDA
    /// headers found through `CUDA_PATH`); needs the `cuda` cargo feature.
    Cuda,
    /// GPUs through wgpu (Vulkan/Metal/DX12); needs the `gpu` cargo feature.
    Wgpu,
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Backend> {
        match s {
            "cpu" | "flex" => Ok(Backend::Cpu),
            "cuda" => Ok(Backend::Cuda),
            "wgpu" | "gpu" => Ok(Backend::Wgpu),
            other => Err(Error::Invalid(format!("unknown backend `{other}` (expected cpu, cuda or wgpu)"))),
        }
    }
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Cuda => "cuda",
            Backend::Wgpu => "wgpu",
        }
    }
}

/// The device for a backend, or an error saying how to get it.
pub fn device(backend: Backend) -> Result<Device> {
    match backend {
        Backend::Cpu => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        Backend::Cuda => Ok(Device::cuda(0)),
        #[cfg(not(feature = "cuda"))]
        Backend::Cuda => missing(backend, "cuda"),
        #[cfg(feature = "gpu")]
        Backend::Wgpu => Ok(Device::wgpu(Default::default())),
        #[cfg(not(feature = "gpu"))]
        Backend::Wgpu => missing(backend, "gpu"),
    }
}

/// Precision of every float of the network (weights, activations, gradients, optimiser state).
/// burn 0.22 has no mixed-precision training (no autocast, no f32 master weights, no loss
/// scaling): a device runs at one float type, which this sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    F32,
    Bf16,
    F16,
}

impl std::str::FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Precision> {
        match s {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            "f16" => Ok(Precision::F16),
            other => Err(Error::Invalid(format!("unknown float type `{other}` (expected f32, bf16 or f16)"))),
        }
    }
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
            Precision::F16 => "f16",
        }
    }
}

/// The device for a backend with its floats at `precision`.
pub fn device_at(backend: Backend, precision: Precision) -> Result<Device> {
    let mut dev = device(backend)?;
    let dtype = match precision {
        Precision::F32 => return Ok(dev),
        Precision::Bf16 => FloatDType::BF16,
        Precision::F16 => FloatDType::F16,
    };
    if !dev.supports_dtype(dtype) {
        return Err(Error::Invalid(format!("the {} device does not compute in {}", backend.name(), precision.name())));
    }
    dev.configure(DeviceConfig::default().float_dtype(dtype))
        .map_err(|e| Error::Invalid(format!("setting the {} device to {}: {e:?}", backend.name(), precision.name())))?;
    Ok(dev)
}

#[allow(dead_code)] // unused when every backend is built
fn missing(backend: Backend, feature: &str) -> Result<Device> {
    Err(Error::Invalid(format!(
        "this binary was built without the {} backend; rebuild with `--features {feature}`",
        backend.name()
    )))
}
