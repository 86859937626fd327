//! Checks, before anything links against it, that the MuJoCo in `MUJOCO_DYNAMIC_LINK_DIR` is the
//! pinned 3.17.0 library that `scripts/fetch-mujoco.sh` installs. A missing, corrupt or
//! different library stops the build here with one message that says what to run, instead of a
//! linker error or a crash at run time.

use sha2::{Digest, Sha256};
use std::path::PathBuf;

const LIBRARY: &str = "libmujoco.so.3.17.0";
const LIBRARY_SHA256: &str = "23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad";
const FIX: &str = "run `scripts/fetch-mujoco.sh --force` (and unset MUJOCO_DYNAMIC_LINK_DIR if you set it yourself)";

fn fail(what: String) -> ! {
    eprintln!("error: {what}; {FIX}");
    panic!("capture needs MuJoCo 3.17.0: {what}; {FIX}");
}

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") else {
        fail("MUJOCO_DYNAMIC_LINK_DIR is not set (.cargo/config.toml sets it)".into());
    };
    let dir = PathBuf::from(dir);
    let library = dir.join(LIBRARY);
    println!("cargo::rerun-if-changed={}", library.display());
    println!(
        "cargo::rerun-if-changed={}",
        dir.join("libmujoco.so").display()
    );
    if !dir.join("libmujoco.so").exists() {
        fail(format!("{} holds no libmujoco.so", dir.display()));
    }
    let bytes = match std::fs::read(&library) {
        Ok(bytes) => bytes,
        Err(error) => fail(format!(
            "cannot read {} ({error}); it must be MuJoCo 3.17.0",
            library.display()
        )),
    };
    let digest = Sha256::digest(&bytes);
    let hex: String = digest.iter().map(|byte| format!("{byte:02x}")).collect();
    if hex != LIBRARY_SHA256 {
        fail(format!(
            "{} is corrupt or not the PyPI mujoco==3.17.0 build (sha256 {hex}, expected {LIBRARY_SHA256})",
            library.display()
        ));
    }
}
