//! Ant-v4 (default `use_contact_forces=False`): a quadruped paid for the torso's forward
//! velocity plus a healthy bonus; terminated when the torso leaves z in [0.2, 1.0].

use pofd_core::{EnvSpec, Info, SimState};

use super::numpy::{norm, sum_of_squares};
use super::sim::{Noise, Sim};
use super::{Dynamics, EnvRng, Transition};
use crate::Error;
use crate::mujoco::ObjKind;

pub struct Ant {
    spec: &'static EnvSpec,
    sim: Sim,
    torso: usize,
}

impl Ant {
    pub fn new(spec: &'static EnvSpec) -> Result<Ant, Error> {
        let sim = Sim::new(spec, 5)?;
        let torso = sim.model().require_id(ObjKind::Body, "torso")?;
        Ok(Ant { spec, sim, torso })
    }

    /// The torso's xy from `xpos`, as the last forward evaluation left it.
    fn torso_xy(&self) -> [f64; 2] {
        let p = &self.sim.data.xpos()[3 * self.torso..];
        [p[0], p[1]]
    }

    /// qpos[2:] ++ qvel.
    fn observe(&self, obs: &mut [f64]) {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        let (pos, vel) = obs.split_at_mut(qpos.len() - 2);
        pos.copy_from_slice(&qpos[2..]);
        vel.copy_from_slice(qvel);
    }

    fn is_healthy(&self) -> bool {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        qpos.iter().chain(qvel).all(|x| x.is_finite()) && (0.2..=1.0).contains(&qpos[2])
    }
}

impl Dynamics for Ant {
    fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(0.1), Noise::Normal(0.1));
        self.observe(obs);
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.sim.restore(state)?;
        self.observe(obs);
        Ok(())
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

    fn state(&self) -> SimState {
        self.sim.state()
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.torso_xy()[0])
    }
}
