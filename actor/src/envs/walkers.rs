//! Hopper-v4 and Walker2d-v4: planar walkers paid for forward velocity plus a healthy bonus,
//! terminated when they fall. They differ only in their health rule.

use pofd_core::{EnvSpec, Info};

use super::numpy::sum_of_squares;
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;

/// When a walker counts as healthy (still standing).
#[derive(Debug, Clone, Copy)]
enum Health {
    /// Hopper: every entry of `concat(qpos, qvel)[2:]` in (-100, 100), z in (0.7, inf),
    /// angle in (-0.2, 0.2).
    Hopper,
    /// Walker2d: z in (0.8, 2.0), angle in (-1, 1); no state-range check.
    Walker2d,
}

pub struct Walker {
    sim: Sim,
    health: Health,
}

impl Walker {
    pub fn hopper(spec: &'static EnvSpec) -> Result<Walker, Error> {
        Ok(Walker {
            sim: Sim::new(spec, 4)?,
            health: Health::Hopper,
        })
    }

    pub fn walker2d(spec: &'static EnvSpec) -> Result<Walker, Error> {
        Ok(Walker {
            sim: Sim::new(spec, 4)?,
            health: Health::Walker2d,
        })
    }

    fn is_healthy(&self) -> bool {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        let (z, angle) = (qpos[1], qpos[2]);
        match self.health {
            Health::Hopper => {
                let in_range = |x: &f64| -100.0 < *x && *x < 100.0;
                qpos[2..].iter().chain(qvel).all(in_range) && 0.7 < z && -0.2 < angle && angle < 0.2
            }
            Health::Walker2d => 0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0,
        }
    }
}

impl MujocoEnv for Walker {
    sim_field!();

    /// qpos[1:] (root x excluded) ++ clip(qvel, -10, 10).
    fn observe(&self, obs: &mut [f64]) {
        let (qpos, qvel) = (self.sim.data.qpos(), self.sim.data.qvel());
        let (pos, vel) = obs.split_at_mut(qpos.len() - 1);
        pos.copy_from_slice(&qpos[1..]);
        for (o, v) in vel.iter_mut().zip(qvel) {
            *o = v.clamp(-10.0, 10.0);
        }
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(5e-3), Noise::Uniform(5e-3));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let x_before = self.sim.data.qpos()[0];
        let warning = self.sim.simulate(action);
        let x_after = self.sim.data.qpos()[0];
        let x_velocity = (x_after - x_before) / self.sim.dt;
        // The healthy bonus is paid on every step, the terminating one included
        // (`terminate_when_unhealthy`).
        let reward = (x_velocity + 1.0) - 1e-3 * sum_of_squares(action);
        let terminated = !self.is_healthy();
        self.observe(obs);
        Transition {
            reward,
            terminated,
            info: Info::from_terms(&[("x_position", x_after), ("x_velocity", x_velocity)]),
            warning,
        }
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.sim.data.qpos()[0])
    }
}
