//! The `pofd` binary's run path: the MuJoCo library directory the build linked against
//! (`DEP_MUJOCO_LIB_DIR`, passed on by pofd-mujoco-sys when the library is not the system's,
//! as PyPI's wheel library under `scripts/setup.sh`'s directory is), so that `pofd` runs from
//! any shell without `LD_LIBRARY_PATH`. The linker writes it as DT_RUNPATH, which an
//! `LD_LIBRARY_PATH` still comes before (`tools/compare_mujoco.py` relies on that).

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_MUJOCO_LIB_DIR");
    if let Ok(dir) = std::env::var("DEP_MUJOCO_LIB_DIR") {
        println!("cargo:rustc-link-arg-bins=-Wl,-rpath,{dir}");
    }
}
