//! InvertedDoublePendulum-v4: balance two poles on a cart; paid 10 minus penalties for the
//! tip's distance from upright and for the hinge velocities; terminated when the tip drops
//! to z <= 1.

use pofd_core::{EnvSpec, Info};

use super::numpy::pow2;
use super::sim::{MujocoEnv, Noise, Sim, sim_field};
use super::{EnvRng, Transition};
use crate::Error;
use crate::mujoco::ObjKind;

pub struct InvertedDoublePendulum {
    sim: Sim,
    tip: usize,
}

impl InvertedDoublePendulum {
    pub fn new(spec: &'static EnvSpec) -> Result<InvertedDoublePendulum, Error> {
        let sim = Sim::new(spec, 5)?;
        let tip = sim.model().require_id(ObjKind::Site, "tip")?;
        Ok(InvertedDoublePendulum { sim, tip })
    }

    /// The tip site's (x, z), as the last forward evaluation left it.
    fn tip_xz(&self) -> (f64, f64) {
        let p = &self.sim.data.site_xpos()[3 * self.tip..];
        (p[0], p[2])
    }
}

impl MujocoEnv for InvertedDoublePendulum {
    sim_field!();

    /// [x, sin(hinges), cos(hinges), clip(qvel, -10, 10), clip(qfrc_constraint, -10, 10)].
    fn observe(&self, obs: &mut [f64]) {
        let d = &self.sim.data;
        let q = d.qpos();
        obs[0] = q[0];
        obs[1] = q[1].sin();
        obs[2] = q[2].sin();
        obs[3] = q[1].cos();
        obs[4] = q[2].cos();
        for (o, v) in obs[5..8].iter_mut().zip(d.qvel()) {
            *o = v.clamp(-10.0, 10.0);
        }
        for (o, v) in obs[8..11].iter_mut().zip(d.qfrc_constraint()) {
            *o = v.clamp(-10.0, 10.0);
        }
    }

    fn reset_sim(&mut self, rng: &mut EnvRng) {
        self.sim
            .reset_noisy(rng, Noise::Uniform(0.1), Noise::Normal(0.1));
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let warning = self.sim.simulate(action);
        self.observe(obs);
        let (x, z) = self.tip_xz();
        let dist_penalty = 0.01 * pow2(x) + pow2(z - 2.0);
        let qvel = self.sim.data.qvel();
        let (v1, v2) = (qvel[1], qvel[2]);
        let vel_penalty = 1e-3 * pow2(v1) + 5e-3 * pow2(v2);
        Transition {
            reward: (10.0 - dist_penalty) - vel_penalty,
            terminated: z <= 1.0,
            info: Info::default(),
            warning,
        }
    }
}
