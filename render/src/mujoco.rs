//! A MuJoCo env's state drawn by MuJoCo's own renderer (`mjv_updateScene`, `mjr_render`) into
//! an offscreen framebuffer, read back as RGB: what gymnasium's `rgb_array` mode shows.

use std::ffi::CStr;
use std::sync::Arc;

use pofd_actor::mujoco::{Data, Model};
use pofd_core::SimState;
use pofd_mujoco_sys as sys;

use crate::Frame;
use crate::error::{Error, Result};
use crate::osmesa::OffscreenGl;

/// The most geoms a scene holds (gymnasium's renderer allows 1000).
const MAX_GEOMS: i32 = 1000;

/// Where the camera looks from.
#[derive(Debug, Clone, PartialEq)]
pub enum Camera {
    /// The env's own: its model's `track` camera (side on, following the mass centre) where
    /// it has one, otherwise a free camera on the whole model.
    Default,
    /// A free camera on the model's centre.
    Free,
    /// A camera of the model, by name.
    Named(String),
}

/// The renderer of one MuJoCo env; one per thread (its GL context is current on it).
pub struct MujocoRenderer {
    // Declared before `gl`: freed while the GL context still exists.
    context: Box<sys::mjrContext>,
    scene: Box<sys::mjvScene>,
    camera: sys::mjvCamera,
    option: sys::mjvOption,
    data: Data,
    width: u32,
    height: u32,
    _gl: OffscreenGl,
}

/// The free camera gymnasium's env configures for an env without a `track` camera.
fn free_camera(env: &str, model: &sys::mjModel, camera: &mut sys::mjvCamera) {
    camera.type_ = sys::mjtCamera__mjCAMERA_FREE as i32;
    camera.lookat = model.stat.center;
    camera.distance = 1.5 * model.stat.extent;
    camera.azimuth = 90.0;
    camera.elevation = -20.0;
    match env {
        // Seen from above, as gymnasium's Reacher is.
        "Reacher-v4" => {
            camera.lookat = [0.0; 3];
            camera.distance = 0.9;
            camera.elevation = -90.0;
        }
        "InvertedDoublePendulum-v4" => {
            camera.lookat = [0.0, 0.0, 0.1225];
            camera.distance = 4.1225;
            camera.elevation = 0.0;
        }
        _ => {}
    }
}

impl MujocoRenderer {
    /// A renderer of `env` (a MuJoCo env id) at `width` x `height`.
    pub fn new(env: &'static str, width: u32, height: u32, camera: &Camera) -> Result<Self> {
        let model: Arc<Model> = pofd_actor::envs::model(env)?.expect("a MuJoCo env has a model");
        let raw = model.as_raw();
        // SAFETY: this model was compiled just above and nothing else holds it yet; the
        // offscreen buffer must be at least the frame's size.
        unsafe {
            let global = &mut (*raw).vis.global;
            global.offwidth = global.offwidth.max(width as i32);
            global.offheight = global.offheight.max(height as i32);
        }
        let gl = OffscreenGl::new(width, height)?;
        let mut cam = sys::mjvCamera::default();
        let mut option = sys::mjvOption::default();
        let mut scene = Box::<sys::mjvScene>::default();
        let mut context = Box::<sys::mjrContext>::default();
        // SAFETY: default-initialisers on owned structs; make* allocate inside them for this
        // model, with the GL context current on this thread; freed in Drop.
        unsafe {
            sys::mjv_defaultCamera(&mut cam);
            sys::mjv_defaultOption(&mut option);
            sys::mjv_defaultScene(scene.as_mut());
            sys::mjv_makeScene(raw, scene.as_mut(), MAX_GEOMS);
            sys::mjr_defaultContext(context.as_mut());
            sys::mjr_makeContext(
                raw,
                context.as_mut(),
                sys::mjtFontScale__mjFONTSCALE_150 as i32,
            );
            sys::mjr_setBuffer(sys::mjtFramebuffer__mjFB_OFFSCREEN as i32, context.as_mut());
        }
        if context.currentBuffer != sys::mjtFramebuffer__mjFB_OFFSCREEN as i32 {
            return Err(Error::Context(
                "MuJoCo could not use an offscreen framebuffer in this OpenGL context".into(),
            ));
        }
        // SAFETY: read-only access to the model compiled above.
        let raw_model = unsafe { &*raw };
        let cameras = camera_names(&model, raw_model);
        match camera {
            Camera::Named(name) => {
                let id =
                    cameras
                        .iter()
                        .position(|c| c == name)
                        .ok_or_else(|| Error::UnknownCamera {
                            env,
                            name: name.clone(),
                            valid: if cameras.is_empty() {
                                "none (use `free`)".into()
                            } else {
                                format!("{} and `free`", cameras.join(", "))
                            },
                        })?;
                cam.type_ = sys::mjtCamera__mjCAMERA_FIXED as i32;
                cam.fixedcamid = id as i32;
            }
            Camera::Default if cameras.iter().any(|c| c == "track") => {
                cam.type_ = sys::mjtCamera__mjCAMERA_FIXED as i32;
                cam.fixedcamid = cameras.iter().position(|c| c == "track").unwrap() as i32;
            }
            Camera::Default | Camera::Free => free_camera(env, raw_model, &mut cam),
        }
        Ok(MujocoRenderer {
            context,
            scene,
            camera: cam,
            option,
            data: Data::new(&model)?,
            width,
            height,
            _gl: gl,
        })
    }

    /// The frame of a state of this env.
    pub fn frame(&mut self, state: &SimState) -> Result<Frame> {
        let SimState::Mujoco { qpos, qvel, .. } = state else {
            return Err(pofd_core::Error::StateKind {
                env: "a MuJoCo env",
                expected: "MuJoCo",
                got: state.kind(),
            }
            .into());
        };
        let (nq, nv) = (self.data.model().nq(), self.data.model().nv());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(Error::Context(format!(
                "a state of {} positions and {} velocities for a model of {nq} and {nv}",
                qpos.len(),
                qvel.len()
            )));
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        let _ = self.data.take_warning();
        let model = self.data.model().as_raw();
        let viewport = sys::mjrRect {
            left: 0,
            bottom: 0,
            width: self.width as i32,
            height: self.height as i32,
        };
        let mut rgb = vec![0u8; self.width as usize * self.height as usize * 3];
        // SAFETY: model and data belong together; scene and context were made for this model
        // with the GL context current on this thread (the renderer is !Send); rgb holds the
        // viewport's width * height * 3 bytes.
        unsafe {
            sys::mjv_updateScene(
                model,
                self.data.as_raw(),
                &self.option,
                std::ptr::null(),
                &mut self.camera,
                sys::mjtCatBit__mjCAT_ALL as i32,
                self.scene.as_mut(),
            );
            sys::mjr_render(viewport, self.scene.as_mut(), self.context.as_ref());
            sys::mjr_readPixels(
                rgb.as_mut_ptr(),
                std::ptr::null_mut(),
                viewport,
                self.context.as_ref(),
            );
        }
        Ok(Frame::from_bottom_up(self.width, self.height, rgb))
    }
}

/// The model's camera names, by id.
fn camera_names(model: &Model, raw: &sys::mjModel) -> Vec<String> {
    (0..raw.ncam as usize)
        .map(|id| {
            // SAFETY: id < ncam; mj_id2name returns null or a name owned by the model.
            let name = unsafe {
                sys::mj_id2name(model.as_raw(), sys::mjtObj__mjOBJ_CAMERA as i32, id as i32)
            };
            if name.is_null() {
                String::new()
            } else {
                // SAFETY: non-null, NUL-terminated, lives with the model.
                unsafe { CStr::from_ptr(name) }
                    .to_string_lossy()
                    .into_owned()
            }
        })
        .collect()
}

impl Drop for MujocoRenderer {
    fn drop(&mut self) {
        // SAFETY: both were made in new, with the GL context current; freed once, before the
        // context itself (field order).
        unsafe {
            sys::mjr_freeContext(self.context.as_mut());
            sys::mjv_freeScene(self.scene.as_mut());
        }
    }
}
