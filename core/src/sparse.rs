//! Which sparse reward a run pays (docs/METHOD.md, "Sparse environments"): the spec string one
//! reward is named by everywhere (CLI `--sparse`, presets; see [`SPEC_FORMS`]), the paper's
//! choice per env, and whether the reward has a state of its own. The wrapper that pays it is
//! `pofd_actor::Sparse`.

use std::fmt;
use std::str::FromStr;

use crate::Error;
use crate::demo::Demonstration;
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
    /// The sparse reward of every step of a demonstration of `env`, as the env would have
    /// paid it: the goal (on the terminating step of an episode shorter than the env's
    /// limit), survival (by the step count), progress (the distance travelled, from the dense
    /// rewards where the env's dense reward is its forward velocity,
    /// [`ForwardReward`](crate::env::ForwardReward)),
    /// threshold and reach (from the observation after each step). A file holds no
    /// observation after an episode's last step: there the last observation stands in for
    /// it, so threshold and reach may differ from the env's on that one step per episode.
    pub fn demo_rewards(&self, env: &EnvSpec, demo: &Demonstration) -> Result<Vec<f32>, Error> {
        let refuse = |why: String| {
            Err(Error::Demo(format!(
                "the per-step rewards of sparse reward `{self}` on {}: {why}",
                env.id
            )))
        };
        let forward = match (self, env.forward_reward, env.dt, &demo.rewards) {
            (SparseSpec::Progress { .. }, Some(f), Some(dt), Some(rewards)) => {
                Some((f, dt, rewards))
            }
            (SparseSpec::Progress { .. }, None, _, _)
            | (SparseSpec::Progress { .. }, _, None, _) => {
                return refuse(
                    "its dense reward is not its forward velocity, so the distance travelled \
                     cannot be read from it"
                        .into(),
                );
            }
            (SparseSpec::Progress { .. }, _, _, None) => {
                return refuse(
                    "the demonstration has no per-step dense rewards (`rews`), from which the \
                     distance travelled is read"
                        .into(),
                );
            }
            _ => None,
        };
        let goal_vector = match (self, env.goal_vector) {
            (SparseSpec::Reach { .. }, None) => {
                return refuse("it has no target to reach".into());
            }
            (_, g) => g,
        };
        let (d, a) = (demo.obs_dim, demo.action_dim);
        let mut rewards = Vec::with_capacity(demo.actions.len() / a.max(1));
        let mut start = 0;
        for &len in &demo.episode_lengths {
            let (mut x, mut units_paid, mut streak) = (0.0f64, 0u64, 0usize);
            for t in 0..len {
                let row = start + t;
                // The observation after step t: the next row, or the last one at the end.
                let after = &demo.obs[(start + (t + 1).min(len - 1)) * d..][..d];
                let paid = match *self {
                    SparseSpec::Goal => {
                        f64::from(u8::from(t + 1 == len && len < env.max_episode_steps))
                    }
                    SparseSpec::Survival { steps, every } => {
                        let elapsed = t + 1;
                        f64::from(u8::from(if every {
                            elapsed >= steps
                        } else {
                            elapsed == steps
                        }))
                    }
                    SparseSpec::Progress { unit } => {
                        let (f, dt, dense) = forward.expect("checked above");
                        x += f.distance(f64::from(dense[row]), &demo.actions[row * a..][..a], dt);
                        let reached = (x / unit).floor();
                        if reached > units_paid as f64 {
                            let new = reached as u64 - units_paid;
                            units_paid = reached as u64;
                            new as f64
                        } else {
                            0.0
                        }
                    }
                    SparseSpec::Threshold { index, value } => {
                        f64::from(u8::from(f64::from(after[index]) > value))
                    }
                    SparseSpec::Reach { eps, hold } => {
                        let (from, to) = goal_vector.expect("checked above");
                        let dist = after[from..to]
                            .iter()
                            .map(|&v| f64::from(v) * f64::from(v))
                            .sum::<f64>()
                            .sqrt();
                        streak = if dist < eps { streak + 1 } else { 0 };
                        if streak == hold {
                            streak = 0;
                            1.0
                        } else {
                            0.0
                        }
                    }
                };
                rewards.push(paid as f32);
            }
            start += len;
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
