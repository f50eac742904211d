//! `pofd bench envs`: single-thread env steps/s of each env against a bare loop of
//! `mj_step x frame_skip` on the same model, in the same run.
//!
//! Both sides see the same work: the env runs pre-drawn random actions with resets on
//! termination or truncation; the bare loop replays the same actions and resets to the same
//! start states at the same steps (mj_resetData, qpos/qvel, mj_forward), so the ratio measures
//! only what the env adds (action checks, obs, reward, rnePostConstraint, warning checks).
//! Rounds alternate env and bare loop and the median of each is reported, because this
//! machine kind is shared and noisy.

use std::time::Instant;

use pofd_core::stats::median;
use pofd_core::{ActionSpec, Env, EnvSpec, SimState};
use rand::{Rng, SeedableRng};

use crate::Error;
use crate::envs;
use crate::mujoco::Data;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchParams {
    /// Env ids; empty means all.
    pub envs: Vec<String>,
    /// Env steps per timed run; None picks a per-env default of about a second.
    pub steps: Option<usize>,
    /// Timed runs of each side.
    pub rounds: usize,
    pub seed: u64,
}

impl BenchParams {
    /// The envs to measure, in registry order when none are named.
    pub fn specs(&self) -> Result<Vec<&'static EnvSpec>, Error> {
        if self.envs.is_empty() {
            return Ok(pofd_core::env::ENV_SPECS.iter().collect());
        }
        Ok(self
            .envs
            .iter()
            .map(|id| pofd_core::env::spec(id))
            .collect::<Result<_, _>>()?)
    }
}

impl Default for BenchParams {
    fn default() -> Self {
        BenchParams {
            envs: Vec::new(),
            steps: None,
            rounds: 3,
            seed: 0,
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    pub env: &'static str,
    pub steps: usize,
    pub resets: usize,
    pub env_steps_per_s: f64,
    /// None for classic-control envs (no simulator to compare with).
    pub bare_steps_per_s: Option<f64>,
}

impl BenchRow {
    pub fn ratio(&self) -> Option<f64> {
        self.bare_steps_per_s.map(|b| self.env_steps_per_s / b)
    }
}

fn default_steps(id: &str) -> usize {
    match id {
        "Humanoid-v4" => 1_500,
        "Ant-v4" | "Walker2d-v4" | "Hopper-v4" => 6_000,
        "CartPole-v1" | "MountainCar-v0" => 200_000,
        _ => 12_000,
    }
}

/// `steps` uniformly random actions of the env's space, flat (`steps x action_dim`).
pub fn random_actions(spec: &EnvSpec, steps: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    match spec.action {
        ActionSpec::Discrete { n } => (0..steps).map(|_| rng.random_range(0..n) as f64).collect(),
        ActionSpec::Box { dim, low, high } => (0..steps * dim)
            .map(|_| rng.random_range(low..high))
            .collect(),
    }
}

/// Runs the env over the actions; returns the elapsed seconds and, when `record` is set,
/// the steps after which it reset and the states it reset to.
fn run_env(
    env: &mut dyn Env,
    actions: &[f64],
    seed: u64,
    record: bool,
) -> Result<(f64, Vec<(usize, SimState)>), Error> {
    let dim = env.spec().action_dim();
    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut resets = Vec::new();
    env.reset(Some(seed), &mut obs)?;
    if record {
        resets.push((0, env.state()));
    }
    let start = Instant::now();
    for (t, a) in actions.chunks_exact(dim).enumerate() {
        let step = env.step(a, &mut obs)?;
        if step.terminated || step.truncated {
            env.reset(None, &mut obs)?;
            if record {
                resets.push((t + 1, env.state()));
            }
        }
    }
    Ok((start.elapsed().as_secs_f64(), resets))
}

fn set_state(data: &mut Data, state: &SimState) {
    if let SimState::Mujoco { qpos, qvel, .. } = state {
        data.reset();
        data.qpos_mut().copy_from_slice(qpos);
        data.qvel_mut().copy_from_slice(qvel);
        data.forward();
    }
}

/// The bare loop over the same actions and resets.
fn run_bare(
    data: &mut Data,
    frame_skip: usize,
    actions: &[f64],
    resets: &[(usize, SimState)],
) -> f64 {
    let dim = data.model().nu();
    let mut next = resets.iter().peekable();
    if let Some((_, s)) = next.next() {
        set_state(data, s);
    }
    let start = Instant::now();
    for (t, a) in actions.chunks_exact(dim).enumerate() {
        data.ctrl_mut().copy_from_slice(a);
        for _ in 0..frame_skip {
            data.step();
        }
        if next.peek().is_some_and(|(at, _)| *at == t + 1) {
            set_state(data, &next.next().unwrap().1);
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let _ = data.take_warning();
    elapsed
}

/// Measures one env.
pub fn bench_env(spec: &'static EnvSpec, params: &BenchParams) -> Result<BenchRow, Error> {
    let steps = params.steps.unwrap_or_else(|| default_steps(spec.id));
    let actions = random_actions(spec, steps, params.seed);
    let mut env = envs::make(spec.id)?;
    // An untimed first pass records the reset schedule (and warms caches).
    let (_, resets) = run_env(env.as_mut(), &actions, params.seed, true)?;
    let model = envs::model(spec.id)?;
    let mut bare = match &model {
        Some(m) => Some(Data::new(m)?),
        None => None,
    };
    let frame_skip = match (&model, spec.dt) {
        (Some(m), Some(dt)) => (dt / m.timestep()).round() as usize,
        _ => 0,
    };
    let (mut env_times, mut bare_times) = (Vec::new(), Vec::new());
    for _ in 0..params.rounds.max(1) {
        env_times.push(run_env(env.as_mut(), &actions, params.seed, false)?.0);
        if let Some(data) = bare.as_mut() {
            bare_times.push(run_bare(data, frame_skip, &actions, &resets));
        }
    }
    Ok(BenchRow {
        env: spec.id,
        steps,
        resets: resets.len() - 1,
        env_steps_per_s: steps as f64 / median(env_times),
        bare_steps_per_s: (!bare_times.is_empty()).then(|| steps as f64 / median(bare_times)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_sides_do_the_same_physics() {
        // The bare loop replays the env's resets, so it must end in the env's final state.
        let spec = pofd_core::env::spec("Hopper-v4").unwrap();
        let actions = random_actions(spec, 300, 4);
        let mut env = envs::make(spec.id).unwrap();
        let (_, resets) = run_env(env.as_mut(), &actions, 4, true).unwrap();
        assert!(
            resets.len() > 2,
            "random Hopper episodes end within 300 steps"
        );
        let model = envs::model(spec.id).unwrap().unwrap();
        let mut data = Data::new(&model).unwrap();
        run_bare(&mut data, 4, &actions, &resets);
        let SimState::Mujoco { qpos, qvel, .. } = env.state() else {
            panic!()
        };
        assert_eq!(data.qpos(), qpos.as_slice());
        assert_eq!(data.qvel(), qvel.as_slice());
    }

    #[test]
    fn a_short_run_reports_every_env() {
        let params = BenchParams {
            envs: vec!["CartPole-v1".into(), "Reacher-v4".into()],
            steps: Some(200),
            rounds: 1,
            seed: 0,
        };
        let rows: Vec<BenchRow> = params
            .specs()
            .unwrap()
            .into_iter()
            .map(|s| bench_env(s, &params).unwrap())
            .collect();
        assert_eq!(rows.len(), 2);
        assert!(rows[0].bare_steps_per_s.is_none() && rows[0].env_steps_per_s > 0.0);
        assert_eq!(rows[1].resets, 4, "Reacher truncates every 50 steps");
        assert!(rows[1].ratio().unwrap() > 0.0);
        let bad = BenchParams {
            envs: vec!["Nope-v0".into()],
            ..params
        };
        assert!(bad.specs().unwrap_err().to_string().contains("Nope-v0"));
    }
}
