//! The paper's sparse rewards (METHOD.md, "Sparse environments") as a wrapper over any env.
//!
//! [`Sparse`] leaves the dense reward in [`Step::reward`] (the paper evaluates on it) and puts
//! the sparse one next to it in [`Step::sparse_reward`]. One spec string names a wrapper
//! everywhere (CLI `--sparse`, presets); see [`SPEC_FORMS`].

use std::fmt;
use std::str::FromStr;

use pofd_core::{Env, EnvSpec, SimState, Step, Termination};

use crate::Error;

/// The valid spec forms, shown with every malformed spec.
pub const SPEC_FORMS: &str = "goal | survival:STEPS[:every] | progress:UNIT | \
                              threshold:OBS_INDEX:VALUE | reach:EPS:HOLD_STEPS";

/// Which sparse reward to pay.
#[derive(Debug, Clone, PartialEq)]
pub enum SparseSpec {
    /// TYPE1: +1 on the step that reaches the goal (MountainCar's flag).
    Goal,
    /// TYPE2: +1 on the step at which the episode length reaches `steps`; with `every`, +1
    /// on that step and each one after it.
    Survival { steps: usize, every: bool },
    /// TYPE3: +1 each time the forward position passes the next multiple of `unit` beyond its
    /// start (root x; Humanoid's mass centre).
    Progress { unit: f64 },
    /// TYPE4: +1 on each step whose observation entry `index` is above `value`.
    Threshold { index: usize, value: f64 },
    /// Reacher's natural sparse reward: +1 each time the fingertip has stayed within `eps` of
    /// the target for `hold` consecutive steps; the streak restarts after the reward.
    Reach { eps: f64, hold: usize },
}

impl SparseSpec {
    /// The sparse type the paper uses for an env, as METHOD.md settles it.
    pub fn paper_default(env_id: &str) -> Option<SparseSpec> {
        Some(match env_id {
            "MountainCar-v0" => SparseSpec::Goal,
            "CartPole-v1" => SparseSpec::Survival {
                steps: 200,
                every: false,
            },
            "Hopper-v4" | "Walker2d-v4" | "Humanoid-v4" => SparseSpec::Progress { unit: 1.0 },
            "HalfCheetah-v4" => SparseSpec::Progress { unit: 15.0 },
            // obs[3] = cos(first hinge angle): the one public reimplementation's reading of
            // the paper's "second pole stays above 0.89".
            "InvertedDoublePendulum-v4" => SparseSpec::Threshold {
                index: 3,
                value: 0.89,
            },
            "Reacher-v4" => SparseSpec::Reach { eps: 0.01, hold: 5 },
            _ => return None,
        })
    }

    /// Checks that the reward can be computed for an env.
    pub fn check(&self, env: &EnvSpec) -> Result<(), Error> {
        let refuse = |reason: String| {
            Err(Error::SparseNotApplicable {
                spec: self.to_string(),
                env: env.id,
                reason,
            })
        };
        match self {
            SparseSpec::Goal if env.termination != Termination::Goal => {
                refuse("its episodes do not end at a goal".into())
            }
            SparseSpec::Progress { .. } if !env.has_forward_position => {
                refuse("it has no forward position".into())
            }
            SparseSpec::Reach { .. } if !env.has_goal_distance => {
                refuse("it has no target to reach".into())
            }
            SparseSpec::Threshold { index, .. } if *index >= env.obs_dim => refuse(format!(
                "observation index {index} is out of range (obs has {} entries)",
                env.obs_dim
            )),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for SparseSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SparseSpec::Goal => write!(f, "goal"),
            SparseSpec::Survival { steps, every } => {
                write!(f, "survival:{steps}{}", if *every { ":every" } else { "" })
            }
            SparseSpec::Progress { unit } => write!(f, "progress:{unit}"),
            SparseSpec::Threshold { index, value } => write!(f, "threshold:{index}:{value}"),
            SparseSpec::Reach { eps, hold } => write!(f, "reach:{eps}:{hold}"),
        }
    }
}

impl FromStr for SparseSpec {
    type Err = Error;

    fn from_str(spec: &str) -> Result<SparseSpec, Error> {
        let bad = |reason: &str| Error::SparseSpec {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let positive = |s: &str, what: &str| -> Result<f64, Error> {
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                _ => Err(bad(&format!("{what} must be a positive number, got `{s}`"))),
            }
        };
        let count = |s: &str, what: &str| -> Result<usize, Error> {
            match s.parse::<usize>() {
                Ok(v) if v > 0 => Ok(v),
                _ => Err(bad(&format!(
                    "{what} must be a positive whole number, got `{s}`"
                ))),
            }
        };
        let parts: Vec<&str> = spec.trim().split(':').collect();
        match parts.as_slice() {
            ["goal"] => Ok(SparseSpec::Goal),
            ["survival", steps] => Ok(SparseSpec::Survival {
                steps: count(steps, "STEPS")?,
                every: false,
            }),
            ["survival", steps, "every"] => Ok(SparseSpec::Survival {
                steps: count(steps, "STEPS")?,
                every: true,
            }),
            ["survival", _, other] => Err(bad(&format!(
                "the third field may only be `every`, got `{other}`"
            ))),
            ["progress", unit] => Ok(SparseSpec::Progress {
                unit: positive(unit, "UNIT")?,
            }),
            ["threshold", index, value] => Ok(SparseSpec::Threshold {
                index: index.parse().map_err(|_| {
                    bad(&format!("OBS_INDEX must be a whole number, got `{index}`"))
                })?,
                value: value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(&format!("VALUE must be a number, got `{value}`")))?,
            }),
            ["reach", eps, hold] => Ok(SparseSpec::Reach {
                eps: positive(eps, "EPS")?,
                hold: count(hold, "HOLD_STEPS")?,
            }),
            [name, ..] if ["goal", "survival", "progress", "threshold", "reach"].contains(name) => {
                Err(bad(&format!("wrong number of fields for `{name}`")))
            }
            _ => Err(bad("unknown sparse reward type")),
        }
    }
}

/// An env whose steps also carry the sparse reward of a [`SparseSpec`].
pub struct Sparse<E> {
    env: E,
    spec: SparseSpec,
    /// Progress: forward position at reset, and how many units have been paid.
    start: f64,
    units_paid: u64,
    /// Reach: consecutive steps within eps.
    streak: usize,
}

impl<E: Env> Sparse<E> {
    pub fn new(env: E, spec: SparseSpec) -> Result<Sparse<E>, Error> {
        spec.check(env.spec())?;
        Ok(Sparse {
            env,
            spec,
            start: 0.0,
            units_paid: 0,
            streak: 0,
        })
    }

    pub fn sparse_spec(&self) -> &SparseSpec {
        &self.spec
    }

    fn start_episode(&mut self) {
        self.start = self.env.forward_position().unwrap_or(0.0);
        self.units_paid = 0;
        self.streak = 0;
    }

    fn sparse_reward(&mut self, step: &Step, obs: &[f64]) -> f64 {
        match self.spec {
            SparseSpec::Goal => f64::from(u8::from(step.terminated)),
            SparseSpec::Survival { steps, every } => {
                let t = self.env.elapsed_steps();
                f64::from(u8::from(if every { t >= steps } else { t == steps }))
            }
            SparseSpec::Progress { unit } => {
                let x = self.env.forward_position().unwrap_or(self.start);
                let reached = ((x - self.start) / unit).floor();
                if reached > self.units_paid as f64 {
                    let new = reached as u64 - self.units_paid;
                    self.units_paid = reached as u64;
                    new as f64
                } else {
                    0.0
                }
            }
            SparseSpec::Threshold { index, value } => f64::from(u8::from(obs[index] > value)),
            SparseSpec::Reach { eps, hold } => {
                let d = self.env.goal_distance().unwrap_or(f64::INFINITY);
                self.streak = if d < eps { self.streak + 1 } else { 0 };
                if self.streak == hold {
                    self.streak = 0;
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

impl<E: Env> Env for Sparse<E> {
    fn spec(&self) -> &'static EnvSpec {
        self.env.spec()
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.env.reset(seed, obs)?;
        self.start_episode();
        Ok(())
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.env.reset_to(state, obs)?;
        self.start_episode();
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, pofd_core::Error> {
        let mut step = self.env.step(action, obs)?;
        step.sparse_reward = Some(self.sparse_reward(&step, obs));
        Ok(step)
    }

    fn state(&self) -> SimState {
        self.env.state()
    }

    fn elapsed_steps(&self) -> usize {
        self.env.elapsed_steps()
    }

    fn forward_position(&self) -> Option<f64> {
        self.env.forward_position()
    }

    fn goal_distance(&self) -> Option<f64> {
        self.env.goal_distance()
    }
}
