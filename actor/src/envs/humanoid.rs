//! Humanoid-v4: a 3D humanoid paid for the mass centre's forward velocity plus an alive bonus;
//! terminated when the torso leaves z in (1.0, 2.0). Its 376-entry observation includes
//! body inertias, velocities, actuator forces and (unclipped, v4) external contact forces.

use pofd_core::{EnvSpec, Info};

use super::numpy::{norm, sum, sum_of_squares};
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;

pub struct Humanoid {
    sim: Sim,
    total_mass: f64,
}

impl Humanoid {
    pub fn new(spec: &'static EnvSpec) -> Result<Humanoid, Error> {
        let sim = Sim::new(spec, 5)?;
        let total_mass = sum(sim.model().body_mass());
        Ok(Humanoid { sim, total_mass })
    }

    /// `sum(body_mass[:, None] * xipos, axis=0) / sum(body_mass)`, xy; the axis-0 sum
    /// accumulates body by body, as numpy's iteration does.
    fn mass_centre(&self) -> [f64; 2] {
        let masses = self.sim.model().body_mass();
        let xipos = self.sim.data.xipos();
        let mut c = [0.0; 2];
        for (m, p) in masses.iter().zip(xipos.chunks_exact(3)) {
            c[0] += m * p[0];
            c[1] += m * p[1];
        }
        [c[0] / self.total_mass, c[1] / self.total_mass]
    }
}

impl MujocoEnv for Humanoid {
    sim_field!();

    fn observe(&self, obs: &mut [f64]) {
        let d = &self.sim.data;
        let parts: [&[f64]; 6] = [
            &d.qpos()[2..],
            d.qvel(),
            d.cinert(),
            d.cvel(),
            d.qfrc_actuator(),
            d.cfrc_ext(),
        ];
        let mut at = 0;
        for p in parts {
            obs[at..at + p.len()].copy_from_slice(p);
            at += p.len();
        }
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(1e-2), Noise::Uniform(1e-2));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let before = self.mass_centre();
        let warning = self.sim.simulate(action);
        let after = self.mass_centre();
        let x_velocity = (after[0] - before[0]) / self.sim.dt;
        let y_velocity = (after[1] - before[1]) / self.sim.dt;
        let forward_reward = 1.25 * x_velocity;
        // Humanoid squares data.ctrl (the unclamped action, same numbers).
        let ctrl_cost = 0.1 * sum_of_squares(self.sim.data.ctrl());
        let z = self.sim.data.qpos()[2];
        let terminated = !(1.0 < z && z < 2.0);
        self.observe(obs);
        Transition {
            reward: (forward_reward + 5.0) - ctrl_cost,
            terminated,
            info: Info::from_terms(&[
                ("reward_linvel", forward_reward),
                ("reward_quadctrl", -ctrl_cost),
                ("reward_alive", 5.0),
                ("x_position", after[0]),
                ("y_position", after[1]),
                ("distance_from_origin", norm(&after)),
                ("x_velocity", x_velocity),
                ("y_velocity", y_velocity),
                ("forward_reward", forward_reward),
            ]),
            warning,
        }
    }

    fn forward_position(&self) -> Option<f64> {
        Some(self.mass_centre()[0])
    }
}
