//! The actor loop: take the newest weights at every chunk boundary, step the envs for one
//! chunk, send it; over any transport. An actor sends at most `max_lag + 1` chunks with one
//! policy version, then waits for the next: chunks the learner would drop as too old are
//! never stepped, so actors do not take cores from the learner for nothing. With
//! `max_lag` 0 the actor waits for every update (the run is the same, step for step, as the
//! in-process trainer).

use std::time::{Duration, Instant};

use pofd_core::EnvSpec;
use pofd_core::link::{ChunkTx, WeightsRx};
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::wire::{self, ChunkHeader};

use crate::Error;
use crate::rollout::Rollout;

pub struct ActorOptions {
    pub header: ChunkHeader,
    pub rollout_steps: usize,
    /// The learner's max policy lag.
    pub max_lag: u64,
}

/// What an actor did, for its log line.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActorStats {
    pub chunks_sent: u64,
    /// Chunks dropped because no learner listened for too long (it was restarting).
    pub chunks_unheard: u64,
    /// Weight messages refused (bad bytes or another env's spaces).
    pub bad_weights: u64,
    pub newest_version: u64,
}

/// How long an unheard chunk is retried before it is dropped as stale.
const RETRY_UNHEARD: Duration = Duration::from_secs(2);

/// Runs until `stop()` says so.
pub fn run(
    rollout: &mut Rollout,
    spec: &'static EnvSpec,
    weights_rx: &mut dyn WeightsRx,
    chunk_tx: &mut dyn ChunkTx,
    opts: &ActorOptions,
    stop: &dyn Fn() -> bool,
) -> Result<ActorStats, Error> {
    let mut stats = ActorStats::default();
    let mut current: Option<PolicyWeights> = None;
    // Chunks sent with the current weights. Every weights message restarts the count, also
    // one not newer than the last: the learner restarted from a checkpoint and waits for
    // chunks of that version.
    let mut sent_with_current = 0u64;
    while !stop() {
        while let Some(bytes) = weights_rx.newest()? {
            match PolicyWeights::from_bytes(&bytes).and_then(|w| w.check_env(spec).map(|_| w)) {
                Ok(w) => {
                    stats.newest_version = w.version;
                    sent_with_current = 0;
                    current = Some(w);
                }
                Err(_) => stats.bad_weights += 1,
            }
        }
        if current.is_none() || sent_with_current > opts.max_lag {
            // Waiting for the learner: a short sleep, not a spin.
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        let weights = current.as_ref().expect("ready implies weights");
        let chunk = rollout.collect(
            &weights.agent,
            &weights.normalizer,
            weights.version,
            opts.rollout_steps,
        )?;
        let bytes = wire::encode(&opts.header, &chunk);
        let since = Instant::now();
        loop {
            if chunk_tx.send(&bytes)? > 0 {
                stats.chunks_sent += 1;
                sent_with_current += 1;
                break;
            }
            // No learner listens (not started yet, or restarting): retry, then give up on
            // this chunk; the next one uses whatever weights the learner publishes.
            if stop() || since.elapsed() > RETRY_UNHEARD {
                stats.chunks_unheard += 1;
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    Ok(stats)
}
