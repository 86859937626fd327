//! Run-time check that the MuJoCo library the loader found is 3.17.0.

use crate::{Result, SimError};

/// MuJoCo's version number as `mj_version` reports it (major·1000 + minor·10 + patch... in
/// MuJoCo 3 it is the header constant `mjVERSION_HEADER`, 3017000 for 3.17.0).
const EXPECTED: u32 = mujoco_rs::mujoco_c::mjVERSION_HEADER;

/// Returns an error, instead of the panic inside mujoco-rs, when the loaded library differs.
pub fn check_mujoco_version() -> Result<()> {
    // SAFETY: mj_version only reads a constant from the loaded library.
    let found = unsafe { mujoco_rs::mujoco_c::mj_version() } as u32;
    if found == EXPECTED {
        return Ok(());
    }
    Err(SimError::MujocoVersion {
        found: found.to_string(),
        expected: EXPECTED.to_string(),
    })
}
