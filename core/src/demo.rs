//! Demonstrations: expert (obs, action) pairs, one or more episodes, with optional rewards
//! and per-episode returns. `obs[t]` is the observation on which `actions[t]` was taken.

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::env::{ActionSpec, EnvSpec};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    pub env_id: String,
    /// Where it came from: a checkpoint, an imported file, ...
    pub source: String,
    pub obs_dim: usize,
    /// Entries per action (1 for a discrete index).
    pub action_dim: usize,
    pub discrete: bool,
    /// `L x obs_dim`, all episodes back to back.
    pub obs: Vec<f32>,
    /// `L x action_dim`.
    pub actions: Vec<f32>,
    /// Per-step dense rewards, when known (`L`).
    pub rewards: Option<Vec<f32>>,
    /// Steps per episode; sums to L.
    pub episode_lengths: Vec<usize>,
    /// Dense return per episode, when known.
    pub episode_returns: Option<Vec<f64>>,
    /// Sparse return per episode, when known.
    pub sparse_returns: Option<Vec<f64>>,
}

/// Largest demonstration accepted: 2^26 floats (256 MiB) of observations.
pub const MAX_DEMO_VALUES: usize = 1 << 26;

impl Demonstration {
    /// Total steps.
    pub fn len(&self) -> usize {
        self.episode_lengths.iter().sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Mean dense return over episodes: the given returns, else the rewards summed.
    pub fn mean_return(&self) -> Option<f64> {
        let returns = self.episode_returns.clone().or_else(|| {
            let rewards = self.rewards.as_ref()?;
            let mut at = 0;
            Some(
                self.episode_lengths
                    .iter()
                    .map(|&n| {
                        let r: f64 = rewards[at..at + n].iter().map(|&x| f64::from(x)).sum();
                        at += n;
                        r
                    })
                    .collect(),
            )
        })?;
        (!returns.is_empty()).then(|| returns.iter().sum::<f64>() / returns.len() as f64)
    }

    pub fn mean_sparse_return(&self) -> Option<f64> {
        let s = self.sparse_returns.as_ref()?;
        (!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64)
    }

    /// Checks the demonstration against its env and itself; the error names the field.
    pub fn validate(&self) -> Result<&'static EnvSpec, Error> {
        fn bad<T>(field: &str, msg: String) -> Result<T, Error> {
            Err(Error::Demo(format!("{field}: {msg}")))
        }
        let spec =
            crate::env::spec(&self.env_id).map_err(|e| Error::Demo(format!("env_id: {e}")))?;
        if self.obs_dim != spec.obs_dim {
            return bad(
                "obs_dim",
                format!(
                    "{} but {} observations have {}",
                    self.obs_dim, spec.id, spec.obs_dim
                ),
            );
        }
        let (discrete, action_dim) = match spec.action {
            ActionSpec::Discrete { .. } => (true, 1),
            ActionSpec::Box { dim, .. } => (false, dim),
        };
        if self.discrete != discrete || self.action_dim != action_dim {
            return bad(
                "action_dim",
                format!(
                    "{} {} actions but {} has {}",
                    self.action_dim,
                    if self.discrete {
                        "discrete"
                    } else {
                        "continuous"
                    },
                    spec.id,
                    spec.action_space()
                ),
            );
        }
        let steps = self.len();
        if steps == 0 || self.episode_lengths.contains(&0) {
            return bad(
                "episode_lengths",
                "a demonstration needs at least one step in every episode".into(),
            );
        }
        if steps.saturating_mul(self.obs_dim) > MAX_DEMO_VALUES {
            return bad(
                "obs",
                format!("{steps} steps is over the size limit of {MAX_DEMO_VALUES} values"),
            );
        }
        let columns = [
            ("obs", self.obs.len(), steps * self.obs_dim),
            ("actions", self.actions.len(), steps * self.action_dim),
        ];
        for (field, got, want) in columns {
            if got != want {
                return bad(
                    field,
                    format!("{got} values, but {steps} steps need {want}"),
                );
            }
        }
        let episodes = self.episode_lengths.len();
        if let Some(r) = &self.rewards
            && r.len() != steps
        {
            return bad("rewards", format!("{} values for {steps} steps", r.len()));
        }
        for (field, v) in [
            ("episode_returns", &self.episode_returns),
            ("sparse_returns", &self.sparse_returns),
        ] {
            if let Some(v) = v {
                if v.len() != episodes {
                    return bad(field, format!("{} values for {episodes} episodes", v.len()));
                }
                if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                    return bad(field, format!("entry {i} is not finite"));
                }
            }
        }
        let finite = |field: &str, v: &[f32]| match v.iter().position(|x| !x.is_finite()) {
            Some(i) => bad(field, format!("entry {i} is not finite")),
            None => Ok(()),
        };
        finite("obs", &self.obs)?;
        finite("actions", &self.actions)?;
        if let Some(r) = &self.rewards {
            finite("rewards", r)?;
        }
        if let ActionSpec::Discrete { n } = spec.action
            && let Some(i) = self
                .actions
                .iter()
                .position(|&a| a.fract() != 0.0 || a < 0.0 || a >= n as f32)
        {
            return bad(
                "actions",
                format!(
                    "entry {i} = {} is not an action index in 0..{n}",
                    self.actions[i]
                ),
            );
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Mutation = Box<dyn Fn(&mut Demonstration)>;

    pub fn cartpole_demo() -> Demonstration {
        Demonstration {
            env_id: "CartPole-v1".into(),
            source: "test".into(),
            obs_dim: 4,
            action_dim: 1,
            discrete: true,
            obs: (0..20).map(|i| i as f32 * 0.01).collect(),
            actions: vec![0.0, 1.0, 1.0, 0.0, 1.0],
            rewards: Some(vec![1.0; 5]),
            episode_lengths: vec![3, 2],
            episode_returns: None,
            sparse_returns: None,
        }
    }

    #[test]
    fn valid_demos_pass_and_returns_come_from_rewards() {
        let d = cartpole_demo();
        assert_eq!(d.validate().unwrap().id, "CartPole-v1");
        assert_eq!(d.mean_return(), Some(2.5));
    }

    #[test]
    fn each_problem_names_its_field() {
        let cases: Vec<(Mutation, &str)> = vec![
            (Box::new(|d| d.env_id = "Nope-v0".into()), "env_id"),
            (Box::new(|d| d.obs_dim = 5), "obs_dim"),
            (Box::new(|d| d.discrete = false), "action_dim"),
            (
                Box::new(|d| {
                    d.obs.pop();
                }),
                "obs",
            ),
            (Box::new(|d| d.actions[1] = 2.0), "actions"),
            (Box::new(|d| d.obs[3] = f32::NAN), "obs"),
            (Box::new(|d| d.rewards = Some(vec![1.0; 4])), "rewards"),
            (
                Box::new(|d| d.episode_returns = Some(vec![1.0])),
                "episode_returns",
            ),
            (
                Box::new(|d| {
                    d.episode_lengths = vec![];
                    d.obs.clear();
                    d.actions.clear();
                    d.rewards = None;
                }),
                "episode_lengths",
            ),
        ];
        for (mutate, field) in cases {
            let mut d = cartpole_demo();
            mutate(&mut d);
            let err = d.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }
}
