//! Which burn backend runs the HTP: a run-time choice (`DeviceArgs`, `--device` or
//! `MANTM_DEVICE`) of every command that runs the network. `flex` (pure-Rust eager CPU) is the
//! default: measured fastest among the CPU backends that build here (see README, Benchmarks).
//! `ndarray` (deprecated in burn 0.22) and the GPU backends `wgpu` and `cuda` are cargo
//! features, off by default; burn's CubeCL `cpu` backend is left out because its build
//! downloads LLVM.

/// A burn backend choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Backend {
    /// burn-flex, the pure-Rust CPU backend.
    Flex,
    /// burn-ndarray (feature `ndarray`).
    #[cfg(feature = "ndarray")]
    #[cfg_attr(feature = "clap", value(name = "ndarray"))]
    NdArray,
    /// WebGPU / Vulkan / Metal (feature `wgpu`).
    #[cfg(feature = "wgpu")]
    Wgpu,
    /// CUDA device 0 (feature `cuda`).
    #[cfg(feature = "cuda")]
    Cuda,
}

impl Backend {
    /// The backend's default device.
    pub fn device(self) -> burn::tensor::Device {
        match self {
            Self::Flex => burn::tensor::Device::flex(),
            // Deprecated upstream; kept behind a feature only to measure it against flex.
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            Self::NdArray => burn::tensor::Device::ndarray(),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => burn::tensor::Device::wgpu(burn::tensor::DeviceKind::default()),
            #[cfg(feature = "cuda")]
            Self::Cuda => burn::tensor::Device::cuda(0),
        }
    }

    /// The backend's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flex => "flex",
            #[cfg(feature = "ndarray")]
            Self::NdArray => "ndarray",
            #[cfg(feature = "wgpu")]
            Self::Wgpu => "wgpu",
            #[cfg(feature = "cuda")]
            Self::Cuda => "cuda",
        }
    }
}

/// The `--device` flag, shared by every command that runs the network.
#[cfg(feature = "clap")]
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct DeviceArgs {
    /// burn backend of the network: flex (CPU); wgpu and cuda when built with the cargo feature
    /// of that name.
    #[arg(long = "device", value_enum, env = "MANTM_DEVICE", default_value = "flex")]
    pub backend: Backend,
}

#[cfg(feature = "clap")]
impl DeviceArgs {
    /// The chosen backend's default device.
    pub fn device(&self) -> burn::tensor::Device {
        self.backend.device()
    }
}
