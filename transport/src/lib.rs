//! pofd-transport: how chunks travel from actors to the learner and weights back, behind one
//! trait pair so the same learner and actor loops run over any of them.
//!
//! - [`ChunkTx`] / [`ChunkRx`]: encoded chunks ([`pofd_core::wire`]), many actors to one
//!   learner, bounded, drop-oldest when the learner falls behind (the learner sees the gap in
//!   each actor's sequence numbers and counts it).
//! - [`WeightsTx`] / [`WeightsRx`]: encoded policy weights, one learner to many actors; a
//!   subscriber only ever wants the newest, including one that joins late.
//! - [`inproc`]: in-process channels (`pofd train`, deterministic tests).
//! - [`shm`]: iceoryx2 shared memory between processes on one host, service names scoped by
//!   run id, event wake-ups instead of busy polling.
//! - [`grpc`]: actors on other hosts, through the learner's ActorService.
//! - [`mix`]: several transports as one (shared-memory and gRPC actors in one run).

pub mod grpc;
pub mod inproc;
pub mod mix;
pub mod shm;

use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("shared memory ({what}): {detail}")]
    Shm { what: &'static str, detail: String },
    #[error("gRPC ({what}): {detail}")]
    Grpc { what: &'static str, detail: String },
    #[error("invalid run id `{0}`: use 1 to 64 of [A-Za-z0-9_-]")]
    RunId(String),
    #[error("the other side of the {0} channel is gone")]
    Disconnected(&'static str),
    #[error("a {what} of {len} bytes is over this channel's limit of {max}")]
    TooLarge {
        what: &'static str,
        len: usize,
        max: usize,
    },
}

/// Sends encoded chunks.
pub trait ChunkTx {
    /// Sends one chunk; returns how many receivers it reached (0: no learner is listening).
    fn send(&mut self, chunk: &[u8]) -> Result<usize, Error>;
}

/// Receives encoded chunks.
pub trait ChunkRx {
    /// Waits up to `timeout` for chunks, then hands every chunk that is there to `each`, in
    /// arrival order; returns how many. May return 0 before the timeout.
    fn recv(&mut self, timeout: Duration, each: &mut dyn FnMut(&[u8])) -> Result<usize, Error>;
}

/// Publishes encoded weights.
pub trait WeightsTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), Error>;
    /// Lets late subscribers see the newest weights (shared memory delivers history only when
    /// the publisher sends or looks for new subscribers); call it while idle.
    fn refresh(&mut self) -> Result<(), Error>;
}

/// Receives encoded weights.
pub trait WeightsRx {
    /// The newest weights published since the last call, if any.
    fn newest(&mut self) -> Result<Option<Vec<u8>>, Error>;
}

/// Checks a run id: it names shared-memory services, so it is kept to a safe alphabet.
pub fn check_run_id(run: &str) -> Result<(), Error> {
    let ok = !run.is_empty()
        && run.len() <= pofd_core::wire::MAX_RUN_ID
        && run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(Error::RunId(run.to_string()))
    }
}

/// Sleeps in short steps until `deadline`, stopping early when `ready` says so: the bounded
/// spin-then-sleep used where no event is available.
pub fn wait_until(deadline: std::time::Instant, mut ready: impl FnMut() -> bool) -> bool {
    loop {
        if ready() {
            return true;
        }
        let now = std::time::Instant::now();
        if now >= deadline {
            return false;
        }
        std::thread::sleep((deadline - now).min(Duration::from_millis(2)));
    }
}
