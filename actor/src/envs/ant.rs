//! Ant-v4 (default `use_contact_forces=False`): a quadruped paid for the torso's forward
//! velocity plus a healthy bonus; terminated when the torso leaves z in [0.2, 1.0].

use pofd_core::{EnvSpec, Info};

use super::numpy::{norm, sum_of_squares};
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;
use crate::mujoco::ObjKind;

pub struct Ant {
    sim: Sim,
    torso: usize,
}

impl Ant {
    pub fn new(spec: &'static EnvSpec) -> Result<Ant, Error> {
        let sim = Sim::new(spec, 5)?;
        let torso = sim.model().require_id(ObjKind::Body, "torso")?;
        Ok(Ant { sim, torso })
    }

    /// The torso's xy from `xpos`, as the last forward evaluation left it.
    fn torso_xy(&self) -> [f64; 2] {
        let p = &self.sim.data.xpos()[3 * self.torso..];
        [p[0], p[1]]
    }

    fn is_healthy(&self) -> bool {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        qpos.iter().chain(qvel).all(|x| x.is_finite()) && (0.2..=1.0).contains(&qpos[2])
    }
}

impl MujocoEnv for Ant {
    sim_field!();

    /// qpos[2:] ++ qvel.
    fn observe(&self, obs: &mut [f64]) {
        self.sim.observe_qpos_qvel(2, obs);
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(0.1), Noise::Normal(0.1));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let before = self.torso_xy();
        let warning = self.sim.simulate(action);
        let after = self.torso_xy();
        let x_velocity = (after[0] - before[0]) / self.sim.dt;
        let y_velocity = (after[1] - before[1]) / self.sim.dt;
        let ctrl_cost = 0.5 * sum_of_squares(action);
        let terminated = !self.is_healthy();
        self.observe(obs);
        Transition {
            reward: (x_velocity + 1.0) - ctrl_cost,
            terminated,
            info: Info::from_terms(&[
                ("reward_forward", x_velocity),
                ("reward_ctrl", -ctrl_cost),
                ("reward_survive", 1.0),
                ("x_position", after[0]),
                ("y_position", after[1]),
                ("distance_from_origin", norm(&after)),
                ("x_velocity", x_velocity),
                ("y_velocity", y_velocity),
                ("forward_reward", x_velocity),
            ]),
            warning,
        }
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.torso_xy()[0])
    }
}
