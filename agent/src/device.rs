//! Device selection: CPU by default, CUDA with the `cuda` feature when a GPU is present.

use candle_core::Device;

use crate::error::Result;

/// The device networks are built on.
///
/// Without the `cuda` cargo feature this is always [`Device::Cpu`]. With it, this is CUDA device 0
/// when one is available (`Device::cuda_if_available`) and the CPU otherwise.
pub fn default_device() -> Result<Device> {
    #[cfg(feature = "cuda")]
    {
        Ok(Device::cuda_if_available(0)?)
    }
    #[cfg(not(feature = "cuda"))]
    {
        Ok(Device::Cpu)
    }
}
