//! HalfCheetah-v4: a planar runner paid for forward velocity; never terminates.

use pofd_core::{EnvSpec, Info};

use super::numpy::sum_of_squares;
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;

pub struct HalfCheetah {
    sim: Sim,
}

impl HalfCheetah {
    pub fn new(spec: &'static EnvSpec) -> Result<HalfCheetah, Error> {
        Ok(HalfCheetah {
            sim: Sim::new(spec, 5)?,
        })
    }
}

impl MujocoEnv for HalfCheetah {
    sim_field!();

    /// qpos[1:] ++ qvel, unclipped.
    fn observe(&self, obs: &mut [f64]) {
        self.sim.observe_qpos_qvel(1, obs);
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(0.1), Noise::Normal(0.1));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let x_before = self.sim.data.qpos()[0];
        let warning = self.sim.simulate(action);
        let x_after = self.sim.data.qpos()[0];
        let x_velocity = (x_after - x_before) / self.sim.dt;
        let ctrl_cost = 0.1 * sum_of_squares(action);
        self.observe(obs);
        Transition {
            reward: x_velocity - ctrl_cost,
            terminated: false,
            info: Info::from_terms(&[
                ("x_position", x_after),
                ("x_velocity", x_velocity),
                ("reward_run", x_velocity),
                ("reward_ctrl", -ctrl_cost),
            ]),
            warning,
        }
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.sim.data.qpos()[0])
    }
}
