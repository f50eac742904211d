//! A run in one process. The actor steps its envs on its own thread and talks to the
//! learner over in-process channels, exactly as actor processes do over shared memory; in
//! sync mode (policy lag 0) it waits for each update, so a seeded run is the same step for
//! step as one actor process against a learner process.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pofd_actor::rollout::Rollout;
use pofd_actor::runner::{self, ActorOptions};
use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::wire::ChunkHeader;
use pofd_learner::TrainConfig;
use pofd_learner::run::{Ended, Run, RunOptions, Start};
use pofd_learner::runner::Gatherer;
use pofd_transport::inproc;

use crate::error::{Error, Result};
use crate::video::Videographer;

/// Where the run name of in-process chunks comes from: there is only one run.
const IN_PROCESS_RUN: &str = "in-process";

/// How a one-process run is watched, and when it stops short of its budget.
#[derive(Debug, Clone, Copy, Default)]
pub struct LocalOptions {
    /// No progress line.
    pub quiet: bool,
    /// Stop as soon as the mean return of the last [`STOP_WINDOW`] episodes reaches it (the
    /// paper's insufficiently trained expert).
    pub stop_at_return: Option<f64>,
    /// A clip of the policy every K iterations, in DIR/videos ([`crate::video`]).
    pub video_every: Option<usize>,
}

/// Trains `config` into `out` in this process.
pub fn train(config: &TrainConfig, out: &Path, local: LocalOptions, start: Start) -> Result<Ended> {
    let sparse = config.sparse_spec()?;
    let demos = crate::demos::load(config, None)?;
    let options = RunOptions {
        start,
        run_id: None,
        stop_at_return: local.stop_at_return,
        quiet: local.quiet,
    };
    let run = Run::open(config, demos.as_ref(), out, &options, None)?;
    let mut videographer = local
        .video_every
        .map(|every| Videographer::start(&config.env, out, every))
        .transpose()?;
    let (chunk_tx, mut chunk_rx) = inproc::chunk_channel(16);
    let (mut weights_tx, hub) = inproc::weights_channel();
    let stop = Arc::new(AtomicBool::new(false));
    let mut gatherer = Gatherer::new(IN_PROCESS_RUN, &config.env, sparse.as_ref(), 0).lossless();
    let actor = {
        let (config, stop, weights_rx) = (config.clone(), stop.clone(), hub.subscribe());
        std::thread::spawn(move || act(&config, sparse, chunk_tx, weights_rx, &stop))
    };
    let finished = run.train(
        &mut gatherer,
        &mut chunk_rx,
        &mut weights_tx,
        &mut |learner, published| {
            if let Some(v) = videographer.as_mut() {
                v.offer(learner.iteration(), published);
            }
        },
        None,
        &|| false,
    );
    stop.store(true, Ordering::Relaxed);
    let acted = actor
        .join()
        .map_err(|_| Error::Invalid("the actor thread panicked".into()))?;
    let finished = finished?;
    acted?;
    if let Some(v) = videographer {
        v.finish(local.quiet)?;
    }
    Ok(finished.ended)
}

/// The in-process actor: the loop of `pofd actor`, over channels.
fn act(
    config: &TrainConfig,
    sparse: Option<SparseSpec>,
    mut chunks: inproc::InprocChunkTx,
    mut weights: inproc::InprocWeightsRx,
    stop: &AtomicBool,
) -> Result<()> {
    let venv = VecEnv::new(&config.env, sparse.as_ref(), config.envs)?;
    let spec = venv.spec();
    let mut rollout = Rollout::new(venv, config.seed, 0)?;
    let opts = ActorOptions {
        header: ChunkHeader {
            run_id: IN_PROCESS_RUN.into(),
            env_id: spec.id.into(),
            sparse: sparse.as_ref().map(SparseSpec::to_string),
        },
        rollout_steps: config.rollout.steps,
        lossless: true,
    };
    runner::run(
        &mut rollout,
        spec,
        &mut weights,
        &mut chunks,
        &opts,
        &|| stop.load(Ordering::Relaxed),
    )?;
    Ok(())
}
