//! The actor loop: take the newest weights at every chunk boundary, step the envs for one
//! chunk, send it; over any transport. Weights come in announcements that also say which
//! chunks the learner lets each actor simulate ([`pofd_core::grant`]); an actor steps only
//! what it is granted ([`Pacing`]), so chunks the learner would drop as too old are never
//! stepped and actors do not take cores from the learner for nothing. With `max_lag` 0 an
//! actor steps one batch per update (the run is the same, step for step, as the in-process
//! trainer).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use pofd_core::EnvSpec;
use pofd_core::grant::{self, Grant};
use pofd_core::link::{ChunkTx, WeightsRx};
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::wire::{self, ChunkHeader};

use crate::Error;
use crate::rollout::Rollout;

pub struct ActorOptions {
    pub header: ChunkHeader,
    pub rollout_steps: usize,
    /// The transport never loses a chunk (in process): a chunk the learner has not heard is
    /// on its way, never lost, so none is sent beyond the grants and a slow update cannot
    /// change what is stepped.
    pub lossless: bool,
}

/// Whether an actor may simulate its next chunk, from its grant in the newest announcement.
/// An actor the learner does not list (not heard yet, or the learner restarted) sends one
/// chunk to become known. Over a transport that can lose a chunk, an actor whose newest chunk
/// an announcement after it still calls unheard, three announcement intervals (at least a
/// second) after it was sent, sends one more, so a lost chunk never stalls the run; a long
/// update, during which nothing is announced, is not taken for a loss.
pub struct Pacing {
    actor_id: u32,
    lossless: bool,
    /// Its grant in the newest announcement; None while the learner does not list it.
    grant: Option<Grant>,
    /// Sequence numbers sent that the learner had not heard at the newest announcement.
    unheard: VecDeque<u64>,
    last_sent: Option<Instant>,
    last_announcement: Option<Instant>,
    newest_version: Option<u64>,
    since_newest: Instant,
    interval: Duration,
}

/// The shortest wait before a chunk the learner has not heard is taken for lost.
const MIN_PATIENCE: Duration = Duration::from_secs(1);

impl Pacing {
    pub fn new(actor_id: u32, lossless: bool) -> Pacing {
        Pacing {
            actor_id,
            lossless,
            grant: None,
            unheard: VecDeque::new(),
            last_sent: None,
            last_announcement: None,
            newest_version: None,
            since_newest: Instant::now(),
            interval: Duration::ZERO,
        }
    }

    /// An announcement of weights of `version` with `grants` arrived.
    pub fn on_announcement(&mut self, version: u64, grants: &[Grant]) {
        if let Some(newest) = self.newest_version.filter(|&v| version > v) {
            self.interval = self.since_newest.elapsed() / (version - newest) as u32;
        }
        if self.newest_version != Some(version) {
            self.since_newest = Instant::now();
        }
        self.newest_version = Some(version);
        self.last_announcement = Some(Instant::now());
        let grant = grants.iter().find(|g| g.actor_id == self.actor_id).copied();
        match grant {
            Some(g) => self.unheard.retain(|&s| s >= g.heard),
            // Not listed (the learner restarted): what it heard before is no longer counted.
            None if self.grant.is_some() => self.unheard.clear(),
            None => {}
        }
        self.grant = grant;
    }

    /// Whether the chunk numbered `sequence` may be simulated now.
    pub fn may_send(&self, sequence: u64) -> bool {
        if self.newest_version.is_none() {
            return false;
        }
        match self.grant {
            // Listed, with the sequence numbers the learner heard (not a restart's).
            Some(g) if sequence >= g.heard => {
                let unheard = self.unheard.len() as u64;
                let announced_since = self.last_announcement > self.last_sent;
                g.room(unheard) > 0 || (unheard > 0 && announced_since && self.lost())
            }
            // Unknown to the learner: one chunk makes it known.
            _ => self.unheard.is_empty() || self.lost(),
        }
    }

    /// The newest chunk sent has waited longer than the learner takes to hear one.
    fn lost(&self) -> bool {
        let patience = (3 * self.interval).max(MIN_PATIENCE);
        !self.lossless && self.last_sent.is_some_and(|t| t.elapsed() > patience)
    }

    /// The chunk numbered `sequence` reached the learner's transport.
    pub fn sent(&mut self, sequence: u64) {
        self.unheard.push_back(sequence);
        self.last_sent = Some(Instant::now());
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
    let mut pacing = Pacing::new(rollout.actor_id(), opts.lossless);
    while !stop() {
        while let Some(bytes) = weights_rx.newest()? {
            let announced = grant::decode(&bytes).and_then(|(grants, weights)| {
                let w = PolicyWeights::from_bytes(weights)?;
                w.check_env(spec)?;
                Ok((grants, w))
            });
            match announced {
                Ok((grants, w)) => {
                    stats.newest_version = w.version;
                    pacing.on_announcement(w.version, &grants);
                    current = Some(w);
                }
                Err(_) => stats.bad_weights += 1,
            }
        }
        if current.is_none() || !pacing.may_send(rollout.next_sequence()) {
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
                pacing.sent(chunk.sequence);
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

    fn grant(heard: u64, until: u64) -> Grant {
        Grant {
            actor_id: 7,
            heard,
            until,
        }
    }

    #[test]
    fn an_actor_the_learner_does_not_list_sends_one_chunk_to_become_known() {
        let mut p = Pacing::new(7, false);
        assert!(!p.may_send(0), "no weights yet");
        p.on_announcement(0, &[]);
        assert!(p.may_send(0));
        p.sent(0);
        assert!(!p.may_send(1), "one chunk, then wait to be heard");
        // Another actor's grant is not this one's.
        p.on_announcement(
            0,
            &[Grant {
                actor_id: 8,
                ..grant(0, 5)
            }],
        );
        assert!(!p.may_send(1));
    }

    #[test]
    fn a_listed_actor_sends_what_it_is_granted_and_no_more() {
        let mut p = Pacing::new(7, false);
        p.on_announcement(1, &[grant(1, 3)]);
        assert!(p.may_send(1));
        p.sent(1);
        assert!(p.may_send(2));
        p.sent(2);
        assert!(!p.may_send(3));
        // Chunk 1 heard, chunk 2 not yet, one more granted.
        p.on_announcement(2, &[grant(2, 4)]);
        assert!(p.may_send(3));
        p.sent(3);
        assert!(!p.may_send(4));
        // The learner restarted: it lists nobody, so the actor makes itself known again.
        p.on_announcement(0, &[]);
        assert!(p.may_send(4));
    }

    #[test]
    fn a_restarted_actor_is_unknown_until_its_new_sequence_is_heard() {
        let mut p = Pacing::new(7, false);
        // The learner remembers this id's earlier life, up to sequence 50.
        p.on_announcement(9, &[grant(50, 52)]);
        assert!(p.may_send(0));
        p.sent(0);
        assert!(!p.may_send(1), "not the old life's grants");
        p.on_announcement(9, &[grant(1, 2)]);
        assert!(p.may_send(1));
    }

    #[test]
    fn a_chunk_unheard_for_long_is_taken_for_lost_except_in_process() {
        for lossless in [false, true] {
            let mut p = Pacing::new(7, lossless);
            p.on_announcement(0, &[grant(0, 1)]);
            p.sent(0);
            assert!(!p.may_send(1));
            std::thread::sleep(Duration::from_millis(1100));
            assert!(
                !p.may_send(1),
                "nothing announced since: the learner is updating"
            );
            p.on_announcement(0, &[grant(0, 1)]);
            assert_eq!(p.may_send(1), !lossless, "lossless {lossless}");
        }
    }
}
