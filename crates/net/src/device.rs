//! Choosing the compute device at run time.
use crate::error::{Error, Result};
use burn::tensor::Device;

/// Which burn backend runs the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Pure-Rust CPU backend (always built).
    Flex,
    /// GPU through wgpu (Vulkan/Metal/DX12); needs the `gpu` cargo feature.
    Wgpu,
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Backend> {
        match s {
            "flex" | "cpu" => Ok(Backend::Flex),
            "wgpu" | "gpu" => Ok(Backend::Wgpu),
            other => Err(Error::Invalid(format!("unknown backend `{other}` (expected flex or wgpu)"))),
        }
    }
}

/// The device for a backend, or an error saying how to get it.
pub fn device(backend: Backend) -> Result<Device> {
    match backend {
        Backend::Flex => Ok(Device::flex()),
        #[cfg(feature = "gpu")]
        Backend::Wgpu => Ok(Device::wgpu(Default::default())),
        #[cfg(not(feature = "gpu"))]
        Backend::Wgpu => {
            Err(Error::Invalid("this binary was built without GPU support; rebuild with `--features gpu`".into()))
        }
    }
}
