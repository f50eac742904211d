//! Swimmer-v4: a three-link swimmer in a viscous fluid, paid for forward velocity.

use pofd_core::{EnvSpec, Info};

use super::numpy::{norm, sum_of_squares};
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;

pub struct Swimmer {
    sim: Sim,
}

impl Swimmer {
    pub fn new(spec: &'static EnvSpec) -> Result<Swimmer, Error> {
        Ok(Swimmer {
            sim: Sim::new(spec, 4)?,
        })
    }

    fn xy(&self) -> [f64; 2] {
        let q = self.sim.data.qpos();
        [q[0], q[1]]
    }
}

impl MujocoEnv for Swimmer {
    sim_field!();

    /// qpos[2:] (x, y excluded) ++ qvel.
    fn observe(&self, obs: &mut [f64]) {
        self.sim.observe_qpos_qvel(2, obs);
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(0.1), Noise::Uniform(0.1));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let before = self.xy();
        let warning = self.sim.simulate(action);
        let after = self.xy();
        let x_velocity = (after[0] - before[0]) / self.sim.dt;
        let y_velocity = (after[1] - before[1]) / self.sim.dt;
        let ctrl_cost = 1e-4 * sum_of_squares(action);
        self.observe(obs);
        Transition {
            reward: x_velocity - ctrl_cost,
            terminated: false,
            info: Info::from_terms(&[
                ("reward_fwd", x_velocity),
                ("reward_ctrl", -ctrl_cost),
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
        Some(self.sim.data.qpos()[0])
    }
}
