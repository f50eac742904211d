//! Generates bindings to MuJoCo 2.2.2 at build time: the one under `MUJOCO_DIR` (`include/`
//! and `lib/`, as `scripts/setup.sh` unpacks PyPI's mujoco 2.2.2 wheel by default), or
//! `MUJOCO_INCLUDE_DIR` and `MUJOCO_LIB_DIR` apart, or the system's (Debian's
//! `libmujoco-dev`). Both libraries have the soname `libmujoco.so.2.2.2` and the same
//! headers, so which one a binary runs on is the dynamic loader's choice at run time
//! (`LD_LIBRARY_PATH` first); a library directory given here is also passed on to the crates
//! that depend on this one (`DEP_MUJOCO_LIB_DIR`), so that the `pofd` binary can name it as
//! its run path and run without `LD_LIBRARY_PATH`.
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
            "MuJoCo headers not found at {}: run scripts/setup.sh, then `source \
             scripts/env.sh` for a build by hand (or set MUJOCO_DIR, or install Debian's \
             libmujoco-dev 2.2.2 and build with POFD_MUJOCO=debian)",
            header.display()
        );
    }
    if let Some(dir) = env::var("MUJOCO_LIB_DIR").ok().or_else(|| under("lib")) {
        println!("cargo:rustc-link-search=native={dir}");
        println!("cargo:lib_dir={dir}");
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
