//! Which sparse reward a run pays (docs/METHOD.md, "Sparse environments"): the spec string one
//! reward is named by everywhere (CLI `--sparse`, presets; see [`SPEC_FORMS`]), the paper's
//! choice per env, and whether the reward has a state of its own. The wrapper that pays it is
//! `pofd_actor::Sparse`.

use std::fmt;
use std::str::FromStr;

use crate::Error;
use crate::env::{EnvSpec, Termination};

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
    /// The sparse reward of every step of a demonstration, where the demonstration alone
    /// determines it: the goal (paid on the terminating step of an episode shorter than
    /// the env's limit) and survival (paid by the step count). The others read the
    /// simulator's state (position, fingertip) or the observation after the last step,
    /// which a demonstration file does not hold.
    pub fn demo_rewards(
        &self,
        episode_lengths: &[usize],
        max_episode_steps: usize,
    ) -> Result<Vec<f32>, Error> {
        let mut rewards = Vec::new();
        for &len in episode_lengths {
            for t in 1..=len {
                let paid = match *self {
                    SparseSpec::Goal => t == len && len < max_episode_steps,
                    SparseSpec::Survival { steps, every } => {
                        if every {
                            t >= steps
                        } else {
                            t == steps
                        }
                    }
                    _ => {
                        return Err(Error::Demo(format!(
                            "the per-step rewards of sparse reward `{self}` cannot be computed \
                             from a demonstration (they need the simulator's state); goal and \
                             survival can"
                        )));
                    }
                };
                rewards.push(f32::from(u8::from(paid)));
            }
        }
        Ok(rewards)
    }

    /// The sparse type the paper uses for an env, as docs/METHOD.md settles it.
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

    /// Entries of the reward's own state ([`Env::reward_state`](crate::env::Env::reward_state)):
    /// 1 where what it pays next depends on more than the observation (how far to the next
    /// unit, how long survived, how long held), 0 where it is a function of the observation
    /// (the goal, the threshold).
    pub fn reward_state_dim(&self) -> usize {
        match self {
            SparseSpec::Progress { .. }
            | SparseSpec::Survival { .. }
            | SparseSpec::Reach { .. } => 1,
            SparseSpec::Goal | SparseSpec::Threshold { .. } => 0,
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_round_trip_and_malformed_ones_show_the_valid_forms() {
        for s in [
            "goal",
            "survival:200",
            "survival:200:every",
            "progress:1",
            "progress:15",
            "threshold:3:0.89",
            "reach:0.01:5",
        ] {
            assert_eq!(s.parse::<SparseSpec>().unwrap().to_string(), s);
        }
        for bad in [
            "",
            "gaol",
            "survival",
            "survival:0",
            "survival:10:often",
            "progress:-1",
            "progress:x",
            "threshold:3",
            "threshold:a:0.5",
            "threshold:1:nan",
            "reach:0.01",
            "reach:0.01:0",
            "goal:1",
        ] {
            let err = bad.parse::<SparseSpec>().unwrap_err().to_string();
            assert!(err.contains(SPEC_FORMS), "{bad}: {err}");
            assert!(err.contains(&format!("`{bad}`")), "{bad}: {err}");
        }
    }

    #[test]
    fn a_spec_that_cannot_apply_to_the_env_is_refused() {
        let refuse = |id: &str, spec: &str| {
            let spec: SparseSpec = spec.parse().unwrap();
            spec.check(crate::env::spec(id).unwrap())
                .unwrap_err()
                .to_string()
        };
        assert!(refuse("Hopper-v4", "goal").contains("goal"));
        assert!(refuse("CartPole-v1", "progress:1").contains("forward position"));
        assert!(refuse("Hopper-v4", "reach:0.01:5").contains("target"));
        assert!(refuse("Hopper-v4", "threshold:11:0").contains("out of range"));
        for s in &crate::env::ENV_SPECS {
            if let Some(spec) = SparseSpec::paper_default(s.id) {
                spec.check(s).unwrap();
            }
        }
    }
}
