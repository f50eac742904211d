//! Generates bindings to the system's MuJoCo 2.2 (Debian's `libmujoco-dev`) at build time.
//!
//! The simulation API (`mj*` functions, types and constants) and MuJoCo's own renderer
//! (`mjv_*`, `mjr_*`, used by `pofd-render` in an offscreen context) are bound; the UI
//! (`mjui_*`) is blocked: the project opens no window.

use std::env;
use std::path::{Path, PathBuf};

fn main() {
    let include = env::var("MUJOCO_INCLUDE_DIR").unwrap_or_else(|_| "/usr/include".to_string());
    let header = Path::new(&include).join("mujoco/mujoco.h");
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-changed={}", header.display());
    if !header.exists() {
        panic!(
            "MuJoCo headers not found at {}: install Debian's libmujoco-dev 2.2.2 \
             (`sudo apt-get install libmujoco-dev libclang-dev`) or set MUJOCO_INCLUDE_DIR",
            header.display()
        );
    }
    if let Ok(dir) = env::var("MUJOCO_LIB_DIR") {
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
