//! Raw bindings to MuJoCo 2.2.2 (PyPI's wheel's build or Debian's `libmujoco-dev`, the same
//! headers; see build.rs), generated at build time by bindgen over `mujoco/mujoco.h`: the simulation API and the renderer, no UI.
//!
//! Everything here is `unsafe` and unchecked; `pofd_actor::mujoco` is the safe wrapper of
//! the simulation, `pofd_render` the one of the renderer.

#![allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    dead_code
)]
#![allow(clippy::all)]

include!(concat!(env!("OUT_DIR"), "/mujoco_bindings.rs"));

/// The library version these bindings were written against (`mj_version()` of 2.2.2).
pub const EXPECTED_VERSION: i32 = 222;
