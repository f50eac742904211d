//! Watching a policy, or what it was shown: frames of an env's state, and videos of them.
//!
//! - [`Renderer`] draws one env's [`SimState`]: MuJoCo envs through MuJoCo's own renderer in an
//!   offscreen OpenGL context that needs no display ([`mujoco`], over Mesa's OSMesa:
//!   [`osmesa`]), CartPole and MountainCar as gymnasium draws them ([`classic`]).
//! - [`clip`] runs episodes, of a policy or of a demonstration, into a [`Clip`] of frames.
//! - [`video`] writes a clip as a GIF, or an MP4 through ffmpeg.
//!
//! A renderer holds a GL context current on its thread, so it is not `Send`: make one where
//! it is used.

#![deny(unsafe_code)]

pub mod classic;
pub mod clip;
mod error;
#[allow(unsafe_code)]
pub mod mujoco;
#[allow(unsafe_code)]
pub mod osmesa;
pub mod video;

use pofd_core::{EnvSpec, SimState};

pub use clip::{Clip, ClipOptions, demo_clip, policy_clip};
pub use error::{Error, Result};
pub use mujoco::Camera;
pub use video::{VideoFormat, write_video};

/// Lowers the calling thread's priority to the least (nice 19), so that clips drawn beside
/// training take only the CPU training leaves (on Linux the nice value is a thread's own).
/// Best effort: where it is refused, the thread keeps its priority.
#[allow(unsafe_code)]
pub fn yield_to_others() {
    // SAFETY: setpriority and gettid read and write no memory of this program.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, 19);
    }
}

/// An RGB image, rows top to bottom, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Frame {
    /// From OpenGL's order, rows bottom to top.
    fn from_bottom_up(width: u32, height: u32, rgb: Vec<u8>) -> Frame {
        let row = width as usize * 3;
        let rgb = rgb.chunks_exact(row).rev().flatten().copied().collect();
        Frame { width, height, rgb }
    }
}

/// Frames of one env.
pub struct Renderer {
    spec: &'static EnvSpec,
    draw: Draw,
}

enum Draw {
    Mujoco(Box<mujoco::MujocoRenderer>),
    CartPole { width: u32, height: u32 },
    MountainCar { width: u32, height: u32 },
}

/// gymnasium's frame size for an env: 600 x 400 for classic control, 480 x 480 for MuJoCo.
pub fn default_size(env: &str) -> (u32, u32) {
    if pofd_actor::envs::model_xml(env).is_some() {
        (480, 480)
    } else {
        (600, 400)
    }
}

impl Renderer {
    /// A renderer of `env` at `width` x `height` (16 to 4096 pixels a side).
    pub fn new(env: &str, width: u32, height: u32, camera: &Camera) -> Result<Renderer> {
        let spec = pofd_core::env::spec(env)?;
        if !(16..=4096).contains(&width) || !(16..=4096).contains(&height) {
            return Err(Error::Size { width, height });
        }
        let draw = match spec.id {
            "CartPole-v1" => Draw::CartPole { width, height },
            "MountainCar-v0" => Draw::MountainCar { width, height },
            id => Draw::Mujoco(Box::new(mujoco::MujocoRenderer::new(
                id, width, height, camera,
            )?)),
        };
        if !matches!(draw, Draw::Mujoco(_)) && *camera != Camera::Default {
            return Err(Error::UnknownCamera {
                env: spec.id,
                name: format!("{camera:?}"),
                valid: "none: a classic-control env is drawn from the one view gymnasium has"
                    .into(),
            });
        }
        Ok(Renderer { spec, draw })
    }

    pub fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    /// The env's own frame rate: 1 / dt (gymnasium's `render_fps`; MountainCar's is 30).
    pub fn fps(&self) -> f64 {
        self.spec.dt.map_or(30.0, |dt| 1.0 / dt)
    }

    /// The frame of `state`, a state of this renderer's env.
    pub fn frame(&mut self, state: &SimState) -> Result<Frame> {
        match &mut self.draw {
            Draw::Mujoco(r) => r.frame(state),
            Draw::CartPole { width, height } => classic::cartpole(state, *width, *height),
            Draw::MountainCar { width, height } => classic::mountaincar(state, *width, *height),
        }
    }
}
