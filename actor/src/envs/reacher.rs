//! Reacher-v4: a two-link arm reaching for a random target. Its dense reward is computed
//! from the state *before* the step (gymnasium's order); it never terminates and is
//! truncated at 50 steps.

use pofd_core::{EnvSpec, Info};
use rand::Rng;

use super::numpy::{norm, sum_of_squares};
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;
use crate::mujoco::ObjKind;

pub struct Reacher {
    sim: Sim,
    fingertip: usize,
    target: usize,
}

impl Reacher {
    pub fn new(spec: &'static EnvSpec) -> Result<Reacher, Error> {
        let sim = Sim::new(spec, 2)?;
        let fingertip = sim.model().require_id(ObjKind::Body, "fingertip")?;
        let target = sim.model().require_id(ObjKind::Body, "target")?;
        Ok(Reacher {
            sim,
            fingertip,
            target,
        })
    }

    /// `xpos[fingertip] - xpos[target]`, as the last forward evaluation left them.
    fn fingertip_to_target(&self) -> [f64; 3] {
        let x = self.sim.data.xpos();
        let (f, t) = (&x[3 * self.fingertip..], &x[3 * self.target..]);
        [f[0] - t[0], f[1] - t[1], f[2] - t[2]]
    }
}

impl MujocoEnv for Reacher {
    sim_field!();

    /// cos(joints) ++ sin(joints) ++ target xy ++ joint velocities ++ fingertip - target.
    fn observe(&self, obs: &mut [f64]) {
        let d = &self.sim.data;
        let (q, v) = (d.qpos(), d.qvel());
        obs[0] = q[0].cos();
        obs[1] = q[1].cos();
        obs[2] = q[0].sin();
        obs[3] = q[1].sin();
        obs[4..6].copy_from_slice(&q[2..4]);
        obs[6..8].copy_from_slice(&v[0..2]);
        obs[8..11].copy_from_slice(&self.fingertip_to_target());
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        let mut qpos = Noise::Uniform(0.1).around(rng, &self.sim.init_qpos);
        let goal = loop {
            let g: [f64; 2] = [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)];
            if norm(&g) < 0.2 {
                break g;
            }
        };
        qpos[2..4].copy_from_slice(&goal);
        let mut qvel = Noise::Uniform(0.005).around(rng, &[0.0; 4]);
        qvel[2..4].fill(0.0);
        self.sim.set_state(&qpos, &qvel);
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let reward_dist = -norm(&self.fingertip_to_target());
        let reward_ctrl = -sum_of_squares(action);
        let warning = self.sim.simulate(action);
        self.observe(obs);
        Transition {
            reward: reward_dist + reward_ctrl,
            terminated: false,
            info: Info::from_terms(&[("reward_dist", reward_dist), ("reward_ctrl", reward_ctrl)]),
            warning,
        }
    }

    fn goal_distance(&self) -> Option<f64> {
        Some(norm(&self.fingertip_to_target()))
    }
}
