//! The agent and its observation normaliser as one flat, versioned byte buffer: what the
//! learner ships to actors and what checkpoints hold.
//!
//! Layout (little endian), format 3:
//! `b"POFDW"`, format u16, kind u8 (0 categorical, 1 Gaussian), out_dim u32, low f64, high f64,
//! acting u8 (0 sample, 1 greedy, 2 deterministic, 3 squashed, 4 uniform) and its parameter f64
//! (greedy: epsilon; deterministic: noise; else 0), obs_dim u32, reward_state_dim u32 (what the critic reads past the
//! observation), n_hidden u32, hidden u32 x n_hidden, policy version u64, n_params u64,
//! params f32 x n_params (policy layers weight then bias, log-std, value layers),
//! normaliser count f64, clip f64, mean f64 x obs_dim, var f64 x obs_dim,
//! then an FNV-1a 64 checksum of everything before it. Formats 2 (before the off-policy
//! methods) and 1 (before the critic could read the reward state) are the same without the
//! acting mode (they sample), format 1 also without reward_state_dim; both are still read.

use super::agent::{Acting, ActionKind, Agent, Layout};
use crate::Error;
use crate::env::EnvSpec;
use crate::normalizer::ObsNormalizer;

const MAGIC: &[u8; 5] = b"POFDW";
pub const FORMAT: u16 = 3;

/// An agent, its observation normaliser and the learner's policy version they are.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    /// The learner's policy version these weights are.
    pub version: u64,
    pub agent: Agent,
    pub normalizer: ObsNormalizer,
}

/// FNV-1a 64 of `bytes`: the checksum of the weights buffer and of announcements.
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x100_0000_01b3)
    })
}

impl PolicyWeights {
    pub fn from_agent(agent: &Agent, normalizer: &ObsNormalizer, version: u64) -> PolicyWeights {
        PolicyWeights {
            version,
            agent: agent.clone(),
            normalizer: normalizer.clone(),
        }
    }

    /// Checks that these weights fit an env's spaces.
    pub fn check_env(&self, spec: &EnvSpec) -> Result<(), Error> {
        let (kind, agent) = (ActionKind::of(spec), &self.agent);
        if agent.obs_dim != spec.obs_dim || agent.kind != kind {
            return Err(Error::Weights(format!(
                "the policy was made for observations of {} and actions {:?}; {} has {} and {:?}",
                agent.obs_dim, agent.kind, spec.id, spec.obs_dim, kind
            )));
        }
        Ok(())
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let agent = &self.agent;
        let mut b = Vec::with_capacity(64 + 4 * agent.params.len() + 16 * agent.obs_dim);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        let (tag, out, low, high) = match agent.kind {
            ActionKind::Discrete { n } => (0u8, n, 0.0, 0.0),
            ActionKind::Gaussian { dim, low, high } => (1u8, dim, low, high),
        };
        b.push(tag);
        b.extend_from_slice(&(out as u32).to_le_bytes());
        b.extend_from_slice(&low.to_le_bytes());
        b.extend_from_slice(&high.to_le_bytes());
        let (acting, parameter) = match agent.acting {
            Acting::Sample => (0u8, 0.0),
            Acting::Greedy { epsilon } => (1u8, epsilon),
            Acting::Deterministic { noise } => (2u8, noise),
            Acting::Squashed => (3u8, 0.0),
            Acting::Uniform => (4u8, 0.0),
        };
        b.push(acting);
        b.extend_from_slice(&parameter.to_le_bytes());
        b.extend_from_slice(&(agent.obs_dim as u32).to_le_bytes());
        b.extend_from_slice(&(agent.reward_state_dim() as u32).to_le_bytes());
        b.extend_from_slice(&(agent.hidden().len() as u32).to_le_bytes());
        for h in agent.hidden() {
            b.extend_from_slice(&(*h as u32).to_le_bytes());
        }
        b.extend_from_slice(&self.version.to_le_bytes());
        b.extend_from_slice(&(agent.params.len() as u64).to_le_bytes());
        for p in &agent.params {
            b.extend_from_slice(&p.to_le_bytes());
        }
        let m = &self.normalizer.moments;
        b.extend_from_slice(&m.count.to_le_bytes());
        b.extend_from_slice(&self.normalizer.clip.to_le_bytes());
        for x in m.mean.iter().chain(&m.var) {
            b.extend_from_slice(&x.to_le_bytes());
        }
        let sum = fnv1a(&b);
        b.extend_from_slice(&sum.to_le_bytes());
        b
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<PolicyWeights, Error> {
        let bad = |what: String| Error::Weights(what);
        if bytes.len() < MAGIC.len() + 2 + 8 || &bytes[..5] != MAGIC {
            return Err(bad("not a pofd weights buffer (bad magic)".into()));
        }
        let format = u16::from_le_bytes([bytes[5], bytes[6]]);
        if !(1..=FORMAT).contains(&format) {
            return Err(bad(format!(
                "weights format {format}, this pofd reads formats 1 to {FORMAT}"
            )));
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if fnv1a(body) != u64::from_le_bytes(sum.try_into().expect("8 bytes")) {
            return Err(bad(
                "checksum mismatch: the buffer is corrupt or truncated".into()
            ));
        }
        let mut r = Reader { b: body, at: 7 };
        let tag = r.u8()?;
        let out = r.u32()? as usize;
        let (low, high) = (r.f64()?, r.f64()?);
        let kind = match tag {
            0 => ActionKind::Discrete { n: out },
            1 => ActionKind::Gaussian {
                dim: out,
                low,
                high,
            },
            t => return Err(bad(format!("unknown action kind {t}"))),
        };
        let acting = if format < 3 {
            Acting::Sample
        } else {
            match (r.u8()?, r.f64()?, kind) {
                (0, _, _) => Acting::Sample,
                (1, epsilon, ActionKind::Discrete { .. }) if (0.0..=1.0).contains(&epsilon) => {
                    Acting::Greedy { epsilon }
                }
                (2, noise, ActionKind::Gaussian { .. }) if noise.is_finite() && noise >= 0.0 => {
                    Acting::Deterministic { noise }
                }
                (3, _, ActionKind::Gaussian { .. }) => Acting::Squashed,
                (4, _, ActionKind::Gaussian { .. }) => Acting::Uniform,
                (tag, p, _) => {
                    return Err(bad(format!(
                        "acting mode {tag} (parameter {p}) does not fit actions {kind:?}"
                    )));
                }
            }
        };
        let obs_dim = r.u32()? as usize;
        let reward_state_dim = if format == 1 { 0 } else { r.u32()? as usize };
        let n_hidden = r.u32()? as usize;
        if n_hidden > 64 || obs_dim == 0 || out == 0 || reward_state_dim > 64 {
            return Err(bad(format!(
                "implausible shape: obs {obs_dim}, reward state {reward_state_dim}, \
                 {n_hidden} hidden layers, {out} outputs"
            )));
        }
        let hidden = (0..n_hidden)
            .map(|_| r.u32().map(|h| h as usize))
            .collect::<Result<Vec<_>, _>>()?;
        let version = r.u64()?;
        let n = r.u64()? as usize;
        let layout = Layout::acting(kind, acting, obs_dim, reward_state_dim, &hidden);
        let expected = layout.param_count();
        if n != expected {
            return Err(bad(format!(
                "{n} parameters for a network that has {expected} (obs {obs_dim}, hidden {hidden:?})"
            )));
        }
        let params = (0..n).map(|_| r.f32()).collect::<Result<Vec<_>, _>>()?;
        let count = r.f64()?;
        let clip = r.f64()?;
        let mean = (0..obs_dim)
            .map(|_| r.f64())
            .collect::<Result<Vec<_>, _>>()?;
        let var = (0..obs_dim)
            .map(|_| r.f64())
            .collect::<Result<Vec<_>, _>>()?;
        if r.at != body.len() {
            return Err(bad(format!("{} trailing bytes", body.len() - r.at)));
        }
        if params.iter().any(|p| !p.is_finite()) || mean.iter().chain(&var).any(|x| !x.is_finite())
        {
            return Err(bad("non-finite parameter or normaliser statistic".into()));
        }
        let agent = Agent {
            kind,
            obs_dim,
            layout,
            acting,
            params,
        };
        Ok(PolicyWeights {
            version,
            agent,
            normalizer: ObsNormalizer {
                moments: crate::normalizer::RunningMoments { count, mean, var },
                clip,
            },
        })
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], Error> {
        let s = self
            .b
            .get(self.at..self.at + N)
            .ok_or_else(|| Error::Weights(format!("truncated at byte {}", self.at)))?;
        self.at += N;
        Ok(s.try_into().expect("N bytes"))
    }
    fn u8(&mut self) -> Result<u8, Error> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, Error> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, Error> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, Error> {
        Ok(f32::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, Error> {
        Ok(f64::from_le_bytes(self.take()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::PolicyConfig;

    fn weights(id: &str, reward_state_dim: usize) -> PolicyWeights {
        let spec = crate::env::spec(id).unwrap();
        let device = burn::tensor::Device::flex();
        let agent = Agent::new(
            spec,
            reward_state_dim,
            &PolicyConfig {
                hidden: vec![8, 5],
                ..PolicyConfig::default()
            },
            &device,
        );
        let mut norm = ObsNormalizer::new(spec.obs_dim, 10.0);
        norm.moments.update(&vec![0.5; spec.obs_dim * 3]);
        PolicyWeights::from_agent(&agent, &norm, 42)
    }

    #[test]
    fn round_trips_exactly_through_bytes_and_the_agent() {
        for (id, k) in [("Hopper-v4", 0), ("CartPole-v1", 0), ("Hopper-v4", 1)] {
            let w = weights(id, k);
            let back = PolicyWeights::from_bytes(&w.to_bytes()).unwrap();
            assert_eq!(back, w);
            assert_eq!(back.agent.reward_state_dim(), k);
            let again = PolicyWeights::from_agent(&back.agent, &w.normalizer, 42);
            assert_eq!(again, w, "{id}: bytes -> agent -> bytes is exact");
        }
    }

    /// Checkpoints written before the critic could read the reward state still load.
    #[test]
    fn reads_format_1_as_a_critic_of_the_observation_alone() {
        let w = weights("Hopper-v4", 0);
        let bytes = w.to_bytes();
        // Format 1: no acting mode after the bounds and no reward_state_dim after obs_dim
        // (magic 5, format 2, kind 1, out 4, low 8, high 8, acting 1 + 8, obs_dim 4).
        let bounds = 5 + 2 + 1 + 4 + 8 + 8;
        let at = bounds + 9 + 4;
        let mut old = [
            &bytes[..bounds],
            &bytes[bounds + 9..at],
            &bytes[at + 4..bytes.len() - 8],
        ]
        .concat();
        old[5..7].copy_from_slice(&1u16.to_le_bytes());
        let sum = fnv1a(&old);
        old.extend_from_slice(&sum.to_le_bytes());
        assert_eq!(PolicyWeights::from_bytes(&old).unwrap(), w);
    }

    #[test]
    fn carries_the_acting_mode_and_refuses_one_that_does_not_fit() {
        let mut w = weights("CartPole-v1", 0);
        w.agent.acting = Acting::Greedy { epsilon: 0.25 };
        assert_eq!(PolicyWeights::from_bytes(&w.to_bytes()).unwrap(), w);
        let mut gaussian = weights("Hopper-v4", 0);
        gaussian.agent.acting = Acting::Greedy { epsilon: 0.25 };
        let err = PolicyWeights::from_bytes(&gaussian.to_bytes()).unwrap_err();
        assert!(err.to_string().contains("acting mode 1"), "{err}");
        gaussian.agent.acting = Acting::Deterministic { noise: 0.1 };
        assert_eq!(
            PolicyWeights::from_bytes(&gaussian.to_bytes()).unwrap(),
            gaussian
        );
        w.agent.acting = Acting::Deterministic { noise: 0.1 };
        let err = PolicyWeights::from_bytes(&w.to_bytes()).unwrap_err();
        assert!(err.to_string().contains("acting mode 2"), "{err}");
        // A squashed Gaussian (SAC's) outputs its log-stds: twice the policy outputs.
        let (spec, hidden) = (crate::env::spec("Hopper-v4").unwrap(), [8, 5]);
        let kind = ActionKind::of(spec);
        let layout = Layout::acting(kind, Acting::Squashed, spec.obs_dim, 0, &hidden);
        assert_eq!((layout.policy.output(), layout.log_std), (6, 0));
        let params = (0..layout.param_count()).map(|i| i as f32 * 1e-3).collect();
        let squashed = PolicyWeights {
            agent: Agent::squashed(kind, spec.obs_dim, &hidden, params),
            ..gaussian
        };
        assert_eq!(
            PolicyWeights::from_bytes(&squashed.to_bytes()).unwrap(),
            squashed
        );
        w.agent.acting = Acting::Squashed;
        let err = PolicyWeights::from_bytes(&w.to_bytes()).unwrap_err();
        assert!(err.to_string().contains("acting mode 3"), "{err}");
    }

    #[test]
    fn refuses_bad_buffers_with_the_reason() {
        let w = weights("Hopper-v4", 0);
        let bytes = w.to_bytes();
        let err = |b: &[u8]| PolicyWeights::from_bytes(b).unwrap_err().to_string();
        assert!(err(b"nonsense").contains("magic"));
        let mut other_format = bytes.clone();
        other_format[5] = 9;
        assert!(err(&other_format).contains("format 9"));
        assert!(err(&bytes[..bytes.len() - 20]).contains("checksum"));
        let mut flipped = bytes.clone();
        flipped[100] ^= 1;
        assert!(err(&flipped).contains("checksum"));
        // A consistent buffer of the wrong shape for an env.
        let cartpole = crate::env::spec("CartPole-v1").unwrap();
        assert!(
            w.check_env(cartpole)
                .unwrap_err()
                .to_string()
                .contains("CartPole-v1")
        );
        assert!(w.check_env(crate::env::spec("Hopper-v4").unwrap()).is_ok());
        // A buffer whose parameter count disagrees with its shape.
        let mut short = w.clone();
        short.agent.params.pop();
        assert!(err(&short.to_bytes()).contains("parameters"));
    }
}
