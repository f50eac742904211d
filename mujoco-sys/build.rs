//! Generates bindings to MuJoCo 2.2.2 at build time: the system's (Debian's `libmujoco-dev`),
//! or the one under `MUJOCO_DIR` (`include/` and `lib/`, as `POFD_MUJOCO=wheel
//! scripts/setup.sh` unpacks PyPI's mujoco 2.2.2 wheel), or `MUJOCO_INCLUDE_DIR` and
//! `MUJOCO_LIB_DIR` apart. Both libraries have the soname `libmujoco.so.2.2.2` and the same
//! headers, so which one a binary runs on is the dynamic loader's choice at run time
//! (`LD_LIBRARY_PATH`), not the build's.
//!
//! The simulation API (`mj*` functions, types and constants) and MuJoCo's own renderer
//! (`mjv_*`, `mjr_*`, used by `pofd-render` in an offscreen context) are bound; the UI
//! (`mjui_*`) is blocked: the project opens no window.

use std::env;
use std::path::{Path, PathBuf};

fn main() {
    let root = env::var("MUJOCO_DIR").ok();
    let under = |sub: &str| root.as_ref().map(|r| format!("{r}/{sub}"));
    let include = env::var("MUJOCO_INCLUDE_DIR")
        .ok()
        .or_else(|| under("include"))
        .unwrap_or_else(|| "/usr/include".to_string());
    let header = Path::new(&include).join("mujoco/mujoco.h");
    println!("cargo:rerun-if-env-changed=MUJOCO_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-changed={}", header.display());
    if !header.exists() {
        panic!(
            "MuJoCo headers not found at {}: install Debian's libmujoco-dev 2.2.2 \
             (`sudo apt-get install libmujoco-dev libclang-dev`), or run `POFD_MUJOCO=wheel \
             scripts/setup.sh` and source the env.sh it names, or set MUJOCO_DIR",
            header.display()
        );
    }
    if let Some(dir) = env::var("MUJOCO_LIB_DIR").ok().or_else(|| under("lib")) {
        println!("cargo:rustc-link-search=native={dir}");
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");

    let bindings = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{include}"))
        .allowlist_function("mj.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .blocklist_function("mjui_.*")
        .blocklist_type("mjui.*|mjUI.*")
        .derive_default(true)
        .layout_tests(false)
        .generate()
        .expect("bindgen failed on mujoco/mujoco.h");
    let out = PathBuf::from(env::var("OUT_DIR").unwrap()).join("mujoco_bindings.rs");
    bindings
        .write_to_file(out)
        .expect("cannot write the MuJoCo bindings");
}
