//! The learner loop over a transport: gather chunks from any number of actors into batches,
//! refusing what cannot be trusted, run one [`Learner::update`] per batch, announce the new
//! weights with the chunks each actor may simulate next ([`crate::grants`]). The same loop
//! runs over in-process channels, shared memory and gRPC.

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use pofd_core::chunk::Chunk;
use pofd_core::grant;
use pofd_core::link::{ChunkRx, WeightsTx};
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::sparse::SparseSpec;
use pofd_core::wire;
use serde::{Deserialize, Serialize};

use crate::grants::Granter;
use crate::{Error, IterationMetrics, Learner};

/// What happened to the chunks that arrived (cumulative).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Intake {
    pub accepted: u64,
    /// Acted with a policy older than the lag allows.
    pub stale: u64,
    /// Bytes that do not decode to a valid chunk (the error names the column).
    pub invalid: u64,
    /// Of another run or env.
    pub foreign: u64,
    /// Paid by another reward than the run's: another sparse reward, or none in a sparse run
    /// (or one in a dense run). Never trained on: it would leak that reward into the run.
    #[serde(default)]
    pub other_reward: u64,
    /// Missing from an actor's sequence (overwritten in a full buffer), counted from the
    /// first chunk this learner heard from it (a restarted learner does not count what the
    /// actor sent its predecessor).
    pub lost: u64,
    /// Acted with a policy newer than the learner's: one a killed learner made and lost
    /// (its successor goes on from the last checkpoint). Its log-probabilities and its
    /// observations' coordinates are of weights this learner never had.
    #[serde(default)]
    pub ahead: u64,
}

impl Intake {
    /// The share of the chunks that arrived whole and of this run that were too old to
    /// train on: steps the actors simulated for nothing.
    pub fn stale_fraction(&self) -> f64 {
        self.stale as f64 / (self.accepted + self.stale).max(1) as f64
    }
}

/// Turns arriving bytes into batches for one run.
pub struct Gatherer {
    run_id: String,
    env_id: String,
    /// The run's sparse reward as chunk headers name it.
    sparse: Option<String>,
    max_lag: u64,
    next_sequence: HashMap<u32, u64>,
    pending: Vec<Chunk>,
    granter: Granter,
    pub intake: Intake,
    /// Stale chunks by actor id, for the closing line: which actor falls behind.
    pub stale_by_actor: BTreeMap<u32, u64>,
    /// The last refusal, for logs.
    pub last_refusal: Option<String>,
}

impl Gatherer {
    pub fn new(run_id: &str, env_id: &str, sparse: Option<&SparseSpec>, max_lag: u64) -> Gatherer {
        Gatherer {
            run_id: run_id.into(),
            env_id: env_id.into(),
            sparse: sparse.map(SparseSpec::to_string),
            max_lag,
            next_sequence: HashMap::new(),
            pending: Vec::new(),
            granter: Granter::new(false),
            intake: Intake::default(),
            stale_by_actor: BTreeMap::new(),
            last_refusal: None,
        }
    }

    /// For a transport that loses nothing (in process): a grant is never revoked, however
    /// long an actor takes, so what is stepped does not depend on timing.
    pub fn lossless(mut self) -> Gatherer {
        self.granter = Granter::new(true);
        self
    }

    fn refuse(&mut self, why: String) {
        self.last_refusal = Some(why);
    }

    /// Takes one encoded chunk; `version` is the learner's current policy version.
    pub fn offer(&mut self, bytes: &[u8], version: u64) {
        let (header, chunk) = match wire::decode(bytes) {
            Ok(x) => x,
            Err(e) => {
                self.intake.invalid += 1;
                return self.refuse(e.to_string());
            }
        };
        if header.run_id != self.run_id || header.env_id != self.env_id {
            self.intake.foreign += 1;
            return self.refuse(format!(
                "chunk of run `{}` / {} refused by run `{}` / {}",
                header.run_id, header.env_id, self.run_id, self.env_id
            ));
        }
        if header.sparse != self.sparse {
            self.intake.other_reward += 1;
            let paid = |s: &Option<String>| match s {
                Some(spec) => format!("the sparse reward {spec}"),
                None => "the dense reward alone".into(),
            };
            return self.refuse(format!(
                "chunk paid by {} refused by a run on {}",
                paid(&header.sparse),
                paid(&self.sparse)
            ));
        }
        // It answered a grant, whatever becomes of it below.
        self.granter
            .heard(chunk.actor_id, chunk.sequence, chunk.len(), Instant::now());
        let expected = self
            .next_sequence
            .entry(chunk.actor_id)
            .or_insert(chunk.sequence);
        if chunk.sequence > *expected {
            self.intake.lost += chunk.sequence - *expected;
        }
        *expected = chunk.sequence + 1;
        if chunk.policy_version + self.max_lag < version {
            self.intake.stale += 1;
            *self.stale_by_actor.entry(chunk.actor_id).or_default() += 1;
            return;
        }
        if chunk.policy_version > version {
            self.intake.ahead += 1;
            return self.refuse(format!(
                "chunk of policy version {} refused by a learner at version {version} (a \
                 policy lost with a restarted learner)",
                chunk.policy_version
            ));
        }
        self.intake.accepted += 1;
        self.pending.push(chunk);
    }

    /// Drops pending chunks that became too old for `version`.
    fn expire(&mut self, version: u64) {
        let (lag, by_actor) = (self.max_lag, &mut self.stale_by_actor);
        let before = self.pending.len();
        self.pending.retain(|c| {
            let fresh = c.policy_version + lag >= version;
            if !fresh {
                *by_actor.entry(c.actor_id).or_default() += 1;
            }
            fresh
        });
        self.intake.stale += (before - self.pending.len()) as u64;
    }

    /// `weights` of `version` announced with the grants as they stand, the room left handed
    /// out first.
    fn announce(&mut self, weights: &[u8], version: u64) -> Result<Vec<u8>, Error> {
        self.regrant(version);
        Ok(grant::encode(&self.granter.grants(), weights)?)
    }

    /// Whether the grants changed while the learner waits (one revoked, an actor heard for
    /// the first time): then the same weights are announced again.
    fn regrant(&mut self, version: u64) -> bool {
        let held = self.pending.iter().map(Chunk::len).sum();
        self.granter.grant(held, version, Instant::now())
    }

    /// Whole chunks adding up to at least `steps`, those of the oldest policy first (in
    /// arrival order among equals), if there are enough and no chunk still on its way would
    /// be made too old by training at `version` now: a chunk of older weights that arrives
    /// after newer ones (two actors finishing out of order) is trained on before it grows
    /// too old.
    fn take(&mut self, steps: usize, version: u64) -> Option<Vec<Chunk>> {
        if self.granter.must_wait(version) {
            return None;
        }
        self.pending.sort_by_key(|c| c.policy_version);
        let mut total = 0;
        let n = self.pending.iter().position(|c| {
            total += c.len();
            total >= steps
        })?;
        Some(self.pending.drain(..=n).collect())
    }
}

/// How the loop reports and when it stops.
pub struct Hooks<'a> {
    /// After every iteration (metrics files, checkpoints, progress), with the weights just
    /// published (so that nobody extracts them from the network twice).
    pub on_iteration:
        &'a mut dyn FnMut(&Learner, &IterationMetrics, &PolicyWeights) -> Result<(), Error>,
    pub stop: &'a dyn Fn() -> bool,
}

/// Runs the learner until it is done or `hooks.stop()`; returns the intake counts.
pub fn run(
    learner: &mut Learner,
    gatherer: &mut Gatherer,
    chunks: &mut dyn ChunkRx,
    weights: &mut dyn WeightsTx,
    hooks: Hooks,
) -> Result<Intake, Error> {
    let batch = learner.params().batch;
    gatherer.granter.set_window(batch, gatherer.max_lag);
    let mut announced = learner.weights().to_bytes();
    weights.publish(&gatherer.announce(&announced, learner.version())?)?;
    while !learner.is_done() && !(hooks.stop)() {
        let version = learner.version();
        gatherer.expire(version);
        let Some(batch_chunks) = gatherer.take(batch, version) else {
            chunks.recv(Duration::from_millis(50), &mut |bytes| {
                gatherer.offer(bytes, version)
            })?;
            if gatherer.regrant(version) {
                weights.publish(&gatherer.announce(&announced, version)?)?;
            } else {
                // Late actors get the newest weights only when the publisher looks for them.
                weights.refresh()?;
            }
            continue;
        };
        let mut m = learner.update(&batch_chunks)?;
        let i = &gatherer.intake;
        m.dropped_chunks = (i.stale + i.invalid + i.foreign + i.other_reward + i.ahead) as usize;
        let published = learner.weights();
        announced = published.to_bytes();
        weights.publish(&gatherer.announce(&announced, learner.version())?)?;
        (hooks.on_iteration)(learner, &m, &published)?;
    }
    Ok(gatherer.intake)
}
