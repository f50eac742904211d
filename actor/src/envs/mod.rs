//! The environments and the registry that builds them by id.
//!
//! Each env implements [`Dynamics`]: its physics, reset distribution, observation and reward.
//! [`Episode`] wraps any `Dynamics` into a [`pofd_core::Env`] and owns what every env shares:
//! action validation, the seeded generator, the TimeLimit truncation, and turning a simulator
//! warning into a truncated step.

mod ant;
mod classic;
mod half_cheetah;
mod humanoid;
mod inverted_double_pendulum;
mod numpy;
mod reacher;
mod sim;
mod swimmer;
mod walkers;

use pofd_core::{Env, EnvSpec, Info, SimState, SimWarning, Step};
use rand::SeedableRng;

use crate::Error;

pub use sim::Sim;

/// The generator every env draws its reset distribution from.
pub type EnvRng = rand_pcg::Pcg64;

/// What the physics of one step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub reward: f64,
    pub terminated: bool,
    pub info: Info,
    pub warning: Option<SimWarning>,
}

/// One environment's physics and task, without the episode bookkeeping of [`Episode`].
pub trait Dynamics: Send {
    fn spec(&self) -> &'static EnvSpec;
    /// Draws a start state from the env's reset distribution and writes its observation.
    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]);
    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error>;
    /// One step with an action already checked against the action space.
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition;
    fn state(&self) -> SimState;
    fn forward_position(&self) -> Option<f64> {
        None
    }
    fn goal_distance(&self) -> Option<f64> {
        None
    }
}

/// A [`Dynamics`] with gymnasium's episode semantics: an [`Env`].
pub struct Episode<D> {
    dynamics: D,
    rng: EnvRng,
    elapsed: usize,
}

impl<D: Dynamics> Episode<D> {
    pub fn new(dynamics: D) -> Episode<D> {
        // Unseeded resets draw from a per-process random seed, as gymnasium's do.
        let seed = {
            use std::hash::{BuildHasher, RandomState};
            RandomState::new().hash_one(std::process::id())
        };
        Episode {
            dynamics,
            rng: EnvRng::seed_from_u64(seed),
            elapsed: 0,
        }
    }

    fn check_obs(&self, obs: &[f64]) -> Result<(), pofd_core::Error> {
        let spec = self.dynamics.spec();
        if obs.len() != spec.obs_dim {
            return Err(pofd_core::Error::ObsBuffer {
                env: spec.id,
                expected: spec.obs_dim,
                got: obs.len(),
            });
        }
        Ok(())
    }
}

impl<D: Dynamics> Env for Episode<D> {
    fn spec(&self) -> &'static EnvSpec {
        self.dynamics.spec()
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.check_obs(obs)?;
        if let Some(seed) = seed {
            self.rng = EnvRng::seed_from_u64(seed);
        }
        self.dynamics.reset(&mut self.rng, obs);
        self.elapsed = 0;
        Ok(())
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.check_obs(obs)?;
        self.dynamics.reset_to(state, obs)?;
        self.elapsed = 0;
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, pofd_core::Error> {
        self.check_obs(obs)?;
        let spec = self.dynamics.spec();
        spec.check_action(action)?;
        let t = self.dynamics.step(action, obs);
        self.elapsed += 1;
        Ok(Step {
            reward: t.reward,
            sparse_reward: None,
            terminated: t.terminated,
            truncated: self.elapsed >= spec.max_episode_steps || t.warning.is_some(),
            warning: t.warning,
            info: t.info,
        })
    }

    fn state(&self) -> SimState {
        self.dynamics.state()
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    fn forward_position(&self) -> Option<f64> {
        self.dynamics.forward_position()
    }

    fn goal_distance(&self) -> Option<f64> {
        self.dynamics.goal_distance()
    }
}

/// Builds the env registered under `id`; an unknown id lists the valid ones.
pub fn make(id: &str) -> Result<Box<dyn Env>, Error> {
    let spec = pofd_core::env::spec(id)?;
    fn boxed<D: Dynamics + 'static>(d: D) -> Box<dyn Env> {
        Box::new(Episode::new(d))
    }
    Ok(match spec.id {
        "CartPole-v1" => boxed(classic::CartPole::new(spec)),
        "MountainCar-v0" => boxed(classic::MountainCar::new(spec)),
        "Hopper-v4" => boxed(walkers::Walker::hopper(spec)?),
        "Walker2d-v4" => boxed(walkers::Walker::walker2d(spec)?),
        "HalfCheetah-v4" => boxed(half_cheetah::HalfCheetah::new(spec)?),
        "Swimmer-v4" => boxed(swimmer::Swimmer::new(spec)?),
        "Ant-v4" => boxed(ant::Ant::new(spec)?),
        "Humanoid-v4" => boxed(humanoid::Humanoid::new(spec)?),
        "InvertedDoublePendulum-v4" => {
            boxed(inverted_double_pendulum::InvertedDoublePendulum::new(spec)?)
        }
        "Reacher-v4" => boxed(reacher::Reacher::new(spec)?),
        other => unreachable!("{other} is in ENV_SPECS but has no constructor"),
    })
}

/// The MJCF text pofd embeds for a MuJoCo env id (None for classic-control envs).
pub fn model_xml(id: &str) -> Option<&'static str> {
    sim::model_file(id).map(|(_, xml)| xml)
}

/// The compiled MuJoCo model of an env id, for benchmarks and tests that drive the
/// simulator directly.
pub fn model(id: &str) -> Result<Option<std::sync::Arc<crate::mujoco::Model>>, Error> {
    match sim::model_file(id) {
        None => Ok(None),
        Some((name, xml)) => Ok(Some(crate::mujoco::Model::from_xml_str(name, xml)?)),
    }
}
