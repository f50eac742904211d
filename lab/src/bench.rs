//! Benchmarks' measurements: the in-process trainer's iterations without its threads,
//! timed by part, and the env alone on the same actions (`pofd bench train`); a learner fed
//! recorded chunks as fast as it takes them (`pofd bench learner`); a process tree run to the
//! end with its peak memory (`pofd bench up`).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pofd_actor::VecEnv;
use pofd_actor::rollout::Rollout;
use pofd_core::chunk::Chunk;
use pofd_core::demo::Demonstration;
use pofd_core::env::ActionSpec;
use pofd_learner::run::EventFile;
use pofd_learner::{IterationMetrics, Learner, TrainConfig};

use crate::error::{Error, Result};

/// One trainer's throughput over the timed iterations.
#[derive(Debug, Clone, Copy)]
pub struct TrainTiming {
    pub steps_per_s: f64,
    /// Seconds collecting chunks (env steps and policy inference).
    pub rollout_s: f64,
    /// Seconds in the learner's updates.
    pub update_s: f64,
    /// Seconds writing each iteration's TensorBoard event, as a run does.
    pub events_s: f64,
    pub wall_s: f64,
}

/// 2048 steps of uniformly random actions as a demonstration: its quality does not matter
/// for throughput (imitation's GAIL benchmark uses the same).
pub fn random_demo(env: &str) -> Result<Demonstration> {
    let spec = pofd_core::env::spec(env)?;
    let steps = 2048;
    let mut venv = VecEnv::new(env, None, 1)?;
    venv.reset(0)?;
    let actions = pofd_actor::bench::random_actions(spec, steps, 1);
    let (mut obs, mut lengths, mut at) = (Vec::new(), Vec::new(), 0);
    for row in actions.chunks_exact(spec.action_dim()) {
        obs.extend(venv.obs().iter().map(|&x| x as f32));
        venv.step(row)?;
        for ep in venv.take_finished() {
            lengths.push(ep.length);
            at += ep.length;
        }
    }
    if at < steps {
        lengths.push(steps - at);
    }
    Ok(Demonstration {
        env_id: spec.id.into(),
        source: "random actions".into(),
        obs_dim: spec.obs_dim,
        action_dim: spec.action_dim(),
        discrete: matches!(spec.action, ActionSpec::Discrete { .. }),
        obs,
        actions: actions.iter().map(|&a| a as f32).collect(),
        rewards: None,
        episode_lengths: lengths,
        episode_returns: None,
        sparse_returns: None,
    })
}

/// One iteration of the in-process trainer without its threads: collect a chunk with the
/// current policy, update.
fn iterate(rollout: &mut Rollout, learner: &mut Learner) -> Result<IterationMetrics> {
    let steps = learner.params().config.rollout.steps;
    let t0 = Instant::now();
    let chunk = rollout.collect(
        learner.policy(),
        learner.normalizer(),
        learner.version(),
        steps,
    )?;
    let rollout_s = t0.elapsed().as_secs_f64();
    let mut m = learner.update(&[chunk])?;
    m.rollout_s = rollout_s;
    m.steps_per_s = learner.params().batch as f64 / (rollout_s + m.update_s);
    Ok(m)
}

/// A trainer kept between rounds of timing (warmed up by one untimed iteration), so the
/// rows of a benchmark can be interleaved: each round times every trainer once.
pub struct TimedTrainer {
    rollout: Rollout,
    learner: Learner,
    events: EventFile,
    events_dir: std::path::PathBuf,
}

impl TimedTrainer {
    /// `config` (its budget must hold the warm-up and every timed iteration).
    pub fn new(config: &TrainConfig, demo: Option<&Demonstration>) -> Result<TimedTrainer> {
        let params = config.clone().check()?;
        let sparse = config.sparse_spec()?;
        let mut rollout = Rollout::new(
            VecEnv::new(&config.env, sparse.as_ref(), config.envs)?,
            0,
            0,
        )?;
        let mut learner = Learner::new(params, demo)?;
        // One directory per trainer: gail and gail-imitation share an algo.
        static TRAINERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = TRAINERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let events_dir =
            std::env::temp_dir().join(format!("pofd-bench-events-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&events_dir)?;
        let events = EventFile::open(&events_dir, None)?;
        iterate(&mut rollout, &mut learner)?;
        Ok(TimedTrainer {
            rollout,
            learner,
            events,
            events_dir,
        })
    }

    /// `iterations` more iterations, each writing its TensorBoard event as a run does.
    pub fn time(&mut self, iterations: usize) -> Result<TrainTiming> {
        let start = Instant::now();
        let (mut rollout_s, mut update_s, mut events_s) = (0.0, 0.0, 0.0);
        for _ in 0..iterations {
            let m = iterate(&mut self.rollout, &mut self.learner)?;
            let t0 = Instant::now();
            self.events.record(&m)?;
            events_s += t0.elapsed().as_secs_f64();
            rollout_s += m.rollout_s;
            update_s += m.update_s;
        }
        let wall_s = start.elapsed().as_secs_f64();
        let steps = (self.learner.params().batch * iterations) as f64;
        Ok(TrainTiming {
            steps_per_s: steps / wall_s,
            rollout_s,
            update_s,
            events_s,
            wall_s,
        })
    }
}

impl Drop for TimedTrainer {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.events_dir);
    }
}

/// A run's chunks as `pofd train` makes them (one actor, each iteration's chunk from the
/// policy the last update made), recorded once to feed learners as fast as they take them
/// (`pofd bench learner`). A fresh learner of one thread given them in order is that run again,
/// so every chunk it trains on is on-policy; with more threads the floats drift slightly.
pub struct RecordedRun {
    config: TrainConfig,
    demo: Option<Demonstration>,
    chunks: Vec<Chunk>,
    /// The one actor's env steps/s while recording (its envs and the policy's inference).
    pub actor_steps_per_s: f64,
}

impl RecordedRun {
    /// `iterations` timed iterations of `config` (and one warm-up before them).
    pub fn record(
        config: &TrainConfig,
        demo: Option<&Demonstration>,
        iterations: usize,
    ) -> Result<RecordedRun> {
        let mut config = config.clone();
        config.learner_threads = 1;
        config.steps = (config.rollout.steps * config.envs * (iterations + 1)) as u64;
        let sparse = config.sparse_spec()?;
        let mut rollout = Rollout::new(
            VecEnv::new(&config.env, sparse.as_ref(), config.envs)?,
            0,
            0,
        )?;
        let mut learner = Learner::new(config.clone().check()?, demo)?;
        let (mut chunks, mut rollout_s) = (Vec::new(), 0.0);
        for i in 0..=iterations {
            let t0 = Instant::now();
            let chunk = rollout.collect(
                learner.policy(),
                learner.normalizer(),
                learner.version(),
                config.rollout.steps,
            )?;
            if i > 0 {
                rollout_s += t0.elapsed().as_secs_f64();
            }
            learner.update(std::slice::from_ref(&chunk))?;
            chunks.push(chunk);
        }
        let timed = (config.rollout.steps * config.envs * iterations) as f64;
        Ok(RecordedRun {
            config,
            demo: demo.cloned(),
            chunks,
            actor_steps_per_s: timed / rollout_s,
        })
    }

    /// Env steps of the timed iterations.
    pub fn steps(&self) -> usize {
        self.chunks[1..].iter().map(Chunk::len).sum()
    }

    /// Seconds a fresh learner of `threads` takes to update on the recorded chunks, one
    /// iteration each, the first (its warm-up) untimed.
    pub fn update_seconds(&self, threads: usize) -> Result<f64> {
        let config = TrainConfig {
            learner_threads: threads,
            ..self.config.clone()
        };
        let mut learner = Learner::new(config.check()?, self.demo.as_ref())?;
        learner.update(&self.chunks[..1])?;
        let t0 = Instant::now();
        for chunk in &self.chunks[1..] {
            learner.update(std::slice::from_ref(chunk))?;
        }
        Ok(t0.elapsed().as_secs_f64())
    }
}

/// Seconds the config's envs alone take for `iterations` batches of random actions (the
/// same env count and steps as the trainer's).
pub fn env_seconds(config: &TrainConfig, iterations: usize) -> Result<f64> {
    let spec = pofd_core::env::spec(&config.env)?;
    let sparse = config.sparse_spec()?;
    let mut venv = VecEnv::new(&config.env, sparse.as_ref(), config.envs)?;
    venv.reset(0)?;
    let batch = config.rollout.steps * config.envs;
    let actions = pofd_actor::bench::random_actions(spec, batch, 0);
    let width = spec.action_dim() * config.envs;
    let t0 = Instant::now();
    for _ in 0..iterations {
        for row in actions.chunks_exact(width) {
            venv.step(row)?;
        }
    }
    Ok(t0.elapsed().as_secs_f64())
}

/// One timed run of a process tree.
pub struct Timed {
    pub wall_s: f64,
    /// Peak RSS in MiB by role (`learner`, `actor`, `train`), the largest of its processes.
    pub peak_rss: Vec<(String, f64)>,
}

fn vm_hwm_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn children(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let list = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        for child in list
            .split_whitespace()
            .filter_map(|c| c.parse::<u32>().ok())
        {
            let cmd = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
            let role = String::from_utf8_lossy(&cmd)
                .split('\0')
                .nth(1)
                .unwrap_or("")
                .to_string();
            out.push((child, role));
        }
    }
    out
}

/// Runs `program ARGS` to the end, sampling the peak RSS of it and its children (each
/// named by its first argument). With a companion (`pofd actor --transport grpc ...` args,
/// and the run directory whose endpoints.json gives the learner's URL and the run's token),
/// starts it once the learner is up and stops it at the end.
pub fn time_process(
    program: &Path,
    args: &[String],
    companion: Option<(&[String], &Path)>,
) -> Result<Timed> {
    let start = Instant::now();
    let mut child = Command::new(program)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let me = child.id();
    let mut remote = None;
    let mut peak: Vec<(String, f64)> = Vec::new();
    let mut note = |role: &str, mib: f64| match peak.iter_mut().find(|(r, _)| r == role) {
        Some((_, m)) => *m = m.max(mib),
        None => peak.push((role.to_string(), mib)),
    };
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if let Some(m) = vm_hwm_mib(me) {
            note(&args[0], m);
        }
        if let (None, Some((actor, dir))) = (&remote, companion)
            && let Ok(text) = std::fs::read_to_string(dir.join("endpoints.json"))
            && let Ok(e) = serde_json::from_str::<serde_json::Value>(&text)
            && let Some(url) = e["policy"].as_str()
        {
            let token = e["token"].as_str().map(|t| ["--token-file", t]);
            let spawned = Command::new(program)
                .args(actor)
                .args(["--learner", url])
                .args(token.iter().flatten())
                .stderr(Stdio::null())
                .spawn()?;
            remote = Some(spawned);
        }
        if let Some(m) = remote.as_ref().and_then(|r| vm_hwm_mib(r.id())) {
            note("grpc actor", m);
        }
        for (pid, role) in children(me) {
            if let Some(m) = vm_hwm_mib(pid) {
                note(&role, m);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(mut r) = remote {
        r.kill()?;
        r.wait()?;
    }
    if !status.success() {
        let mut err = String::new();
        use std::io::Read;
        child.stderr.take().map(|mut e| e.read_to_string(&mut err));
        return Err(Error::Invalid(format!(
            "{} {} failed: {err}",
            program.display(),
            args.join(" ")
        )));
    }
    Ok(Timed {
        wall_s,
        peak_rss: peak,
    })
}
