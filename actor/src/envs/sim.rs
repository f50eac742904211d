//! What every MuJoCo env shares: the embedded models, one simulation, gymnasium's
//! `do_simulation` call order, resets and state restore, and [`MujocoEnv`], which gives every
//! MuJoCo env its [`Dynamics`] plumbing once (each env keeps its observation, reset
//! distribution, reward and termination).

use std::sync::Arc;

use pofd_core::{EnvSpec, SimState, SimWarning};
use rand::Rng;
use rand_distr::StandardNormal;

use super::{Dynamics, EnvRng, Transition};
use crate::Error;
use crate::mujoco::{Data, Model};

/// The project's MJCF files (physical parameters of gymnasium 0.29.1's models), embedded.
const MODELS: [(&str, &str, &str); 8] = [
    (
        "Hopper-v4",
        "hopper.xml",
        include_str!("../../models/hopper.xml"),
    ),
    (
        "Walker2d-v4",
        "walker2d.xml",
        include_str!("../../models/walker2d.xml"),
    ),
    (
        "HalfCheetah-v4",
        "half_cheetah.xml",
        include_str!("../../models/half_cheetah.xml"),
    ),
    (
        "Swimmer-v4",
        "swimmer.xml",
        include_str!("../../models/swimmer.xml"),
    ),
    ("Ant-v4", "ant.xml", include_str!("../../models/ant.xml")),
    (
        "Humanoid-v4",
        "humanoid.xml",
        include_str!("../../models/humanoid.xml"),
    ),
    (
        "InvertedDoublePendulum-v4",
        "inverted_double_pendulum.xml",
        include_str!("../../models/inverted_double_pendulum.xml"),
    ),
    (
        "Reacher-v4",
        "reacher.xml",
        include_str!("../../models/reacher.xml"),
    ),
];

/// (file name, MJCF text) of a MuJoCo env id.
pub(super) fn model_file(id: &str) -> Option<(&'static str, &'static str)> {
    MODELS
        .iter()
        .find(|(i, _, _)| *i == id)
        .map(|(_, f, x)| (*f, *x))
}

/// One MuJoCo simulation driven the way gymnasium's `MujocoEnv` drives it.
pub struct Sim {
    pub data: Data,
    pub frame_skip: usize,
    /// `timestep * frame_skip`, in float64 as gymnasium computes it.
    pub dt: f64,
    pub init_qpos: Vec<f64>,
    pub spec: &'static EnvSpec,
}

impl Sim {
    /// Loads the env's embedded model and checks it against the env's spec.
    pub fn new(spec: &'static EnvSpec, frame_skip: usize) -> Result<Sim, Error> {
        let (name, xml) = model_file(spec.id).expect("every MuJoCo env has a model");
        let model: Arc<Model> = Model::from_xml_str(name, xml)?;
        let dt = model.timestep() * frame_skip as f64;
        if spec.dt != Some(dt) || model.nu() != spec.action_dim() {
            return Err(Error::ModelMismatch {
                env: spec.id,
                what: format!(
                    "model dt {dt} and {} actuators, spec dt {:?} and {} actions",
                    model.nu(),
                    spec.dt,
                    spec.action_dim()
                ),
            });
        }
        let init_qpos = model.qpos0().to_vec();
        Ok(Sim {
            data: Data::new(&model)?,
            frame_skip,
            dt,
            init_qpos,
            spec,
        })
    }

    /// The observation `qpos[skip..] ++ qvel`, unclipped (HalfCheetah, Swimmer, Ant).
    pub fn observe_qpos_qvel(&self, skip: usize, obs: &mut [f64]) {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let (pos, vel) = obs.split_at_mut(qpos.len() - skip);
        pos.copy_from_slice(&qpos[skip..]);
        vel.copy_from_slice(qvel);
    }

    pub fn model(&self) -> &Model {
        self.data.model()
    }

    /// gymnasium's `do_simulation`: ctrl = action (MuJoCo clamps internally), `frame_skip`
    /// mj_steps, then one mj_rnePostConstraint so cfrc_ext is filled. Returns the first
    /// warning MuJoCo raised, if any.
    pub fn simulate(&mut self, action: &[f64]) -> Option<SimWarning> {
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
        self.data.take_warning()
    }

    /// gymnasium's reset + `set_state`: mj_resetData, write qpos/qvel, mj_forward.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        // A reset to a state MuJoCo rejects (it resets the data itself) already left it
        // consistent; the warning belongs to no step.
        let _ = self.data.take_warning();
    }

    /// Draws `init_qpos + qpos_noise`, then `qvel_noise` (gymnasium's order), and resets there.
    pub fn reset_noisy(&mut self, rng: &mut EnvRng, qpos_noise: Noise, qvel_noise: Noise) {
        let qpos = qpos_noise.around(rng, &self.init_qpos);
        let qvel = qvel_noise.around(rng, &vec![0.0; self.model().nv()]);
        self.set_state(&qpos, &qvel);
    }

    /// Restores a [`SimState::Mujoco`], checking its shape and values first.
    pub fn restore(&mut self, state: &SimState) -> Result<(), pofd_core::Error> {
        let SimState::Mujoco {
            qpos,
            qvel,
            qacc_warmstart,
            time,
        } = state
        else {
            return Err(pofd_core::Error::StateKind {
                env: self.spec.id,
                expected: "MuJoCo",
                got: state.kind(),
            });
        };
        let (nq, nv) = (self.model().nq(), self.model().nv());
        let check = |what, v: &[f64], n| {
            if v.len() != n {
                Err(pofd_core::Error::StateShape {
                    env: self.spec.id,
                    what,
                    expected: n,
                    got: v.len(),
                })
            } else if v.iter().any(|x| !x.is_finite()) {
                Err(pofd_core::Error::NonFiniteState {
                    env: self.spec.id,
                    what,
                })
            } else {
                Ok(())
            }
        };
        check("qpos", qpos, nq)?;
        check("qvel", qvel, nv)?;
        if let Some(w) = qacc_warmstart {
            check("qacc_warmstart", w, nv)?;
        }
        if !time.is_finite() {
            return Err(pofd_core::Error::NonFiniteState {
                env: self.spec.id,
                what: "time",
            });
        }
        self.set_state(qpos, qvel);
        self.data.set_time(*time);
        if let Some(w) = qacc_warmstart {
            self.data.qacc_warmstart_mut().copy_from_slice(w);
        }
        Ok(())
    }

    pub fn state(&self) -> SimState {
        SimState::Mujoco {
            qpos: self.data.qpos().to_vec(),
            qvel: self.data.qvel().to_vec(),
            qacc_warmstart: Some(self.data.qacc_warmstart().to_vec()),
            time: self.data.time(),
        }
    }
}

/// A reset noise distribution, per entry.
#[derive(Debug, Clone, Copy)]
pub enum Noise {
    /// U(-scale, scale)
    Uniform(f64),
    /// scale * N(0, 1)
    Normal(f64),
}

impl Noise {
    /// `centre + noise`, one draw per entry.
    pub fn around(self, rng: &mut EnvRng, centre: &[f64]) -> Vec<f64> {
        centre
            .iter()
            .map(|c| {
                c + match self {
                    Noise::Uniform(s) => rng.random_range(-s..s),
                    Noise::Normal(s) => s * rng.sample::<f64, _>(StandardNormal),
                }
            })
            .collect()
    }
}

/// The [`MujocoEnv::sim`] and [`MujocoEnv::sim_mut`] of an env whose `Sim` is its field
/// `sim`.
macro_rules! sim_field {
    () => {
        fn sim(&self) -> &Sim {
            &self.sim
        }

        fn sim_mut(&mut self) -> &mut Sim {
            &mut self.sim
        }
    };
}
pub(super) use sim_field;

/// One MuJoCo env's task over its [`Sim`]; [`Dynamics`] follows from it.
pub trait MujocoEnv: Send {
    fn sim(&self) -> &Sim;
    fn sim_mut(&mut self) -> &mut Sim;
    /// Writes the observation of the simulation's current state.
    fn observe(&self, obs: &mut [f64]);
    /// Draws a start state from the env's reset distribution (gymnasium's `reset_model`).
    fn reset_sim(&mut self, rng: &mut EnvRng);
    /// One step with an action already checked against the action space; writes the
    /// observation after it.
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition;
    fn forward_position(&self) -> Option<f64> {
        None
    }
    fn goal_distance(&self) -> Option<f64> {
        None
    }
}

impl<E: MujocoEnv> Dynamics for E {
    fn spec(&self) -> &'static EnvSpec {
        self.sim().spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) {
        self.reset_sim(rng);
        self.observe(obs);
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.sim_mut().restore(state)?;
        self.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        MujocoEnv::step(self, action, obs)
    }

    fn state(&self) -> SimState {
        self.sim().state()
    }

    fn forward_position(&self) -> Option<f64> {
        MujocoEnv::forward_position(self)
    }

    fn goal_distance(&self) -> Option<f64> {
        MujocoEnv::goal_distance(self)
    }
}
