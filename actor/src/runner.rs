//! The actor loop: take the newest weights at every chunk boundary, step the envs for one
//! chunk, send it; over any transport. The actors of a run are paced ([`Pacing`]) so that
//! together they simulate what the learner trains on and no more: chunks the learner would
//! drop as too old are never stepped, so actors do not take cores from the learner for
//! nothing. With `max_lag` 0 an actor waits for every update (the run is the same, step for
//! step, as the in-process trainer).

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
    /// This actor's place among the actors that share the learner's batches: its index
    /// and their count (0 of 1 for an actor on its own).
    pub share: (u64, u64),
    /// Chunks the learner trains on per policy version (its batch over this actor's chunk,
    /// rounded up).
    pub chunks_per_update: u64,
    /// The transport never loses a chunk (in process): a learner that waits is updating, not
    /// missing a chunk, so no chunk beyond the schedule is ever granted and a slow update
    /// cannot change what is stepped.
    pub lossless: bool,
}

/// Which chunks an actor may simulate. The learner trains on `k` chunks per policy version;
/// the `n` actors of a run take the chunks of that schedule in turn (chunk `j` is actor
/// `j mod n`'s), and the schedule may run `max_lag` versions ahead of the newest weights, so
/// the actors together keep at most `max_lag * k` chunks waiting: none grows old enough to
/// be dropped, and the actors still step while the learner updates. Counting starts again
/// at a version that is not newer than the last (the learner restarted from a
/// checkpoint). Over a transport that can lose a chunk, a learner that waits longer than
/// three of its recent update intervals (a chunk was lost) gets one more chunk, so a lost
/// chunk never stalls the run.
pub struct Pacing {
    index: u64,
    actors: u64,
    per_update: u64,
    max_lag: u64,
    /// The version counting started at, and the newest seen.
    first: Option<u64>,
    newest: u64,
    sent: u64,
    /// Chunks granted beyond the schedule because the learner waited.
    extra: u64,
    lossless: bool,
    since_newest: Instant,
    interval: Duration,
}

impl Pacing {
    pub fn new(opts: &ActorOptions) -> Pacing {
        let (index, actors) = opts.share;
        Pacing {
            index,
            actors: actors.max(1),
            per_update: opts.chunks_per_update.max(1),
            max_lag: opts.max_lag,
            first: None,
            newest: 0,
            sent: 0,
            extra: 0,
            lossless: opts.lossless,
            since_newest: Instant::now(),
            interval: Duration::ZERO,
        }
    }

    /// New weights of `version` arrived.
    pub fn on_weights(&mut self, version: u64) {
        match self.first {
            Some(_) if version > self.newest => {
                let elapsed = self.since_newest.elapsed();
                self.interval = elapsed / (version - self.newest) as u32;
            }
            _ => {
                self.first = Some(version);
                self.sent = 0;
                self.extra = 0;
            }
        }
        self.newest = version;
        self.since_newest = Instant::now();
    }

    /// Of the schedule's chunks up to `max_lag` versions past the newest, how many are this
    /// actor's.
    fn owed(&self) -> u64 {
        let versions = self.newest - self.first.unwrap_or(self.newest) + 1 + self.max_lag;
        let total = versions * self.per_update;
        if total > self.index {
            (total - self.index - 1) / self.actors + 1
        } else {
            0
        }
    }

    /// Whether the next chunk may be simulated now.
    pub fn may_send(&mut self) -> bool {
        if self.first.is_none() {
            return false;
        }
        if self.sent < self.owed() + self.extra {
            return true;
        }
        if self.lossless {
            return false;
        }
        let patience = (3 * self.interval).max(Duration::from_secs(1));
        if self.since_newest.elapsed() > patience * (self.extra as u32 + 1) {
            self.extra += 1;
            return true;
        }
        false
    }

    /// A chunk reached the learner.
    pub fn sent(&mut self) {
        self.sent += 1;
    }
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
    let mut pacing = Pacing::new(opts);
    while !stop() {
        while let Some(bytes) = weights_rx.newest()? {
            match PolicyWeights::from_bytes(&bytes).and_then(|w| w.check_env(spec).map(|_| w)) {
                Ok(w) => {
                    stats.newest_version = w.version;
                    pacing.on_weights(w.version);
                    current = Some(w);
                }
                Err(_) => stats.bad_weights += 1,
            }
        }
        if current.is_none() || !pacing.may_send() {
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
                pacing.sent();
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

#[cfg(test)]
mod tests {
    use super::*;

    fn options(index: u64, actors: u64, k: u64, max_lag: u64) -> ActorOptions {
        options_over(index, actors, k, max_lag, false)
    }

    fn options_over(index: u64, actors: u64, k: u64, max_lag: u64, lossless: bool) -> ActorOptions {
        ActorOptions {
            header: ChunkHeader {
                run_id: "r".into(),
                env_id: "CartPole-v1".into(),
                sparse: None,
            },
            rollout_steps: 8,
            max_lag,
            share: (index, actors),
            chunks_per_update: k,
            lossless,
        }
    }

    /// `n` actors and a learner that trains on the `k` oldest chunks whenever it has them:
    /// (chunks dropped as too old, updates made, chunks left waiting at the end).
    fn simulate(n: u64, k: u64, max_lag: u64, updates: u64) -> (u64, u64, usize) {
        let mut actors: Vec<Pacing> = (0..n)
            .map(|i| Pacing::new(&options(i, n, k, max_lag)))
            .collect();
        let (mut version, mut stale, mut made) = (0u64, 0u64, 0u64);
        let mut pending: Vec<u64> = Vec::new();
        actors.iter_mut().for_each(|a| a.on_weights(0));
        while made < updates {
            let before = pending.len();
            for a in &mut actors {
                while a.may_send() {
                    a.sent();
                    pending.push(version);
                }
            }
            pending.retain(|&v| {
                let fresh = v + max_lag >= version;
                stale += u64::from(!fresh);
                fresh
            });
            if pending.len() < k as usize {
                assert!(
                    pending.len() > before,
                    "the learner starved at version {version}"
                );
                continue;
            }
            pending.drain(..k as usize);
            version += 1;
            made += 1;
            actors.iter_mut().for_each(|a| a.on_weights(version));
        }
        (stale, made, pending.len())
    }

    #[test]
    fn the_actors_together_step_what_the_learner_trains_on() {
        for (n, k, lag) in [
            (1, 1, 0),
            (1, 1, 1),
            (2, 1, 1),
            (2, 2, 1),
            (3, 2, 2),
            (4, 1, 1),
        ] {
            let (stale, made, waiting) = simulate(n, k, lag, 200);
            assert_eq!(stale, 0, "{n} actors, {k} chunks a batch, lag {lag}");
            assert_eq!(made, 200);
            assert!(waiting as u64 <= lag * k, "{waiting} chunks wait");
        }
    }

    #[test]
    fn with_no_lag_an_actor_steps_one_chunk_per_version() {
        let mut p = Pacing::new(&options(0, 1, 1, 0));
        assert!(!p.may_send(), "no weights yet");
        p.on_weights(4);
        assert!(p.may_send());
        p.sent();
        assert!(!p.may_send());
        p.on_weights(5);
        assert!(p.may_send());
        p.sent();
        // The learner restarted from an older checkpoint: counting starts again.
        p.on_weights(3);
        assert!(p.may_send());
    }

    #[test]
    fn a_learner_that_waits_gets_one_more_chunk() {
        let mut p = Pacing::new(&options(0, 1, 1, 0));
        p.on_weights(0);
        p.sent();
        assert!(!p.may_send());
        std::thread::sleep(Duration::from_millis(1100));
        assert!(p.may_send(), "a lost chunk must not stall the run");
        p.sent();
        assert!(!p.may_send(), "one more, not a flood");
    }

    /// In process no chunk is lost: a slow update (DDPGfD's first, 256 gradient steps) must
    /// not make the actor step a chunk the learner then drops, which made a seeded run
    /// depend on how long its updates took.
    #[test]
    fn a_lossless_transport_never_gets_a_chunk_beyond_the_schedule() {
        let mut p = Pacing::new(&options_over(0, 1, 1, 0, true));
        p.on_weights(0);
        p.sent();
        std::thread::sleep(Duration::from_millis(1100));
        assert!(
            !p.may_send(),
            "the learner is updating, not missing a chunk"
        );
        p.on_weights(1);
        assert!(p.may_send());
    }
}
