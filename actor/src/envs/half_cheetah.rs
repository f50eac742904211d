//! HalfCheetah-v4: a planar runner paid for forward velocity; never terminates.

use pofd_core::{EnvSpec, Info, SimState};

use super::numpy::sum_of_squares;
use super::sim::{Noise, Sim};
use super::{Dynamics, EnvRng, Transition};
use crate::Error;

pub struct HalfCheetah {
    spec: &'static EnvSpec,
    sim: Sim,
}

impl HalfCheetah {
    pub fn new(spec: &'static EnvSpec) -> Result<HalfCheetah, Error> {
        Ok(HalfCheetah {
            spec,
            sim: Sim::new(spec, 5)?,
        })
    }

    /// qpos[1:] ++ qvel, unclipped.
    fn observe(&self, obs: &mut [f64]) {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        let (pos, vel) = obs.split_at_mut(qpos.len() - 1);
        pos.copy_from_slice(&qpos[1..]);
        vel.copy_from_slice(qvel);
    }
}

impl Dynamics for HalfCheetah {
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

    fn state(&self) -> SimState {
        self.sim.state()
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.sim.data.qpos()[0])
    }
}
