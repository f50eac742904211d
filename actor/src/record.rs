//! Episodes of a policy kept as a demonstration when their dense return lies in a band: the
//! paper's demonstrations, sampled from an insufficiently trained agent (`pofd record`).

use pofd_core::demo::Demonstration;
use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::progress::Ticker;
use rand::SeedableRng;

use crate::{Error, SparseSpec, VecEnv};

/// A closed interval of returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReturnBand {
    pub low: f64,
    pub high: f64,
}

impl std::str::FromStr for ReturnBand {
    type Err = Error;
    fn from_str(s: &str) -> Result<ReturnBand, Error> {
        let bad = || Error::Options(format!("--return-band `{s}`: expected LO:HI with LO <= HI"));
        let (lo, hi) = s.split_once(':').ok_or_else(bad)?;
        let (low, high): (f64, f64) = (
            lo.trim().parse().map_err(|_| bad())?,
            hi.trim().parse().map_err(|_| bad())?,
        );
        if low.partial_cmp(&high).is_none_or(|o| o.is_gt()) {
            return Err(bad());
        }
        Ok(ReturnBand { low, high })
    }
}

/// Episodes of one policy, sampled until `episodes` fall in `band` or `max_tries` ran.
pub struct Recording {
    pub demo: Demonstration,
    /// Dense returns of every sampled episode, kept or not.
    pub sampled: Vec<f64>,
}

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// Episodes to keep.
    pub episodes: usize,
    /// Keep only episodes whose dense return lies in it.
    pub band: Option<ReturnBand>,
    /// Give up after sampling this many episodes.
    pub max_tries: usize,
    pub seed: u64,
    /// Take the most likely action instead of sampling.
    pub deterministic: bool,
    /// A progress line with an ETA on stderr.
    pub progress: bool,
}

/// Records `weights`' policy on `env`; the run's sparse reward, or else the paper's for the
/// env, rides along, so the demonstration also carries its sparse return. `source` says in
/// the demonstration where it came from.
pub fn record(
    weights: &PolicyWeights,
    env: &str,
    sparse: Option<SparseSpec>,
    source: &str,
    options: &RecordOptions,
) -> Result<Recording, Error> {
    let RecordOptions {
        episodes,
        band,
        max_tries,
        seed,
        deterministic,
        progress,
    } = options.clone();
    let spec = pofd_core::env::spec(env)?;
    weights.check_env(spec)?;
    let agent = &weights.agent;
    let sparse = sparse.or_else(|| SparseSpec::paper_default(env));
    let mut venv = VecEnv::new(env, sparse.as_ref(), 1)?;
    venv.reset(seed)?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let (mut normalized, mut decision) = (Vec::new(), Decision::default());
    let mut demo = Demonstration {
        env_id: spec.id.to_string(),
        source: source.to_string(),
        obs_dim: spec.obs_dim,
        action_dim: spec.action_dim(),
        discrete: matches!(spec.action, pofd_core::env::ActionSpec::Discrete { .. }),
        obs: Vec::new(),
        actions: Vec::new(),
        rewards: Some(Vec::new()),
        episode_lengths: Vec::new(),
        episode_returns: Some(Vec::new()),
        sparse_returns: sparse.as_ref().map(|_| Vec::new()),
    };
    let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    let mut sampled = Vec::new();
    let mut ticker = Ticker::new(
        format!("record {env}"),
        "episodes kept",
        episodes as u64,
        !progress,
    );
    while demo.episode_lengths.len() < episodes {
        if sampled.len() >= max_tries {
            let (lo, hi) = sampled
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| {
                    (a.min(r), b.max(r))
                });
            return Err(Error::Options(format!(
                "only {} of {episodes} episodes had a return in the band after {} tries \
                 (returns seen: {lo:.1} to {hi:.1}); widen --return-band or raise --max-tries",
                demo.episode_lengths.len(),
                sampled.len()
            )));
        }
        weights.normalizer.normalize(venv.obs(), &mut normalized);
        agent.decide(&normalized, deterministic, &mut rng, &mut decision);
        obs.extend(venv.obs().iter().map(|&x| x as f32));
        actions.extend(decision.env_actions.iter().map(|&x| x as f32));
        venv.step(&decision.env_actions)?;
        rewards.push(venv.rewards()[0] as f32);
        for ep in venv.take_finished() {
            sampled.push(ep.dense_return);
            let kept = band.is_none_or(|b| (b.low..=b.high).contains(&ep.dense_return));
            if kept && demo.episode_lengths.len() < episodes {
                demo.obs.append(&mut obs);
                demo.actions.append(&mut actions);
                demo.rewards.as_mut().expect("rewards").append(&mut rewards);
                demo.episode_lengths.push(ep.length);
                demo.episode_returns
                    .as_mut()
                    .expect("returns")
                    .push(ep.dense_return);
                if let (Some(s), Some(r)) = (demo.sparse_returns.as_mut(), ep.sparse_return) {
                    s.push(r);
                }
                ticker.advance(1);
            }
            obs.clear();
            actions.clear();
            rewards.clear();
        }
    }
    demo.validate()?;
    Ok(Recording { demo, sampled })
}
