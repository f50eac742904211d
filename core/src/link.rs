//! The transport seam: how encoded chunks travel from actors to the learner and weights back,
//! as one trait pair per direction. The actor and learner loops are written against these
//! traits alone; `pofd-transport` implements them (in-process channels, iceoryx2 shared
//! memory, gRPC, and a mix of them), so neither loop links a transport it does not use.
//!
//! - [`ChunkTx`] / [`ChunkRx`]: encoded chunks ([`crate::wire`]), many actors to one learner,
//!   bounded, drop-oldest when the learner falls behind (the learner sees the gap in each
//!   actor's sequence numbers and counts it).
//! - [`WeightsTx`] / [`WeightsRx`]: encoded policy weights, one learner to many actors; a
//!   subscriber only ever wants the newest, including one that joins late.

use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("shared memory ({what}): {detail}")]
    Shm { what: &'static str, detail: String },
    #[error("gRPC ({what}): {detail}")]
    Grpc { what: &'static str, detail: String },
    #[error("invalid run id `{0}`: use 1 to 64 of [A-Za-z0-9_-]")]
    RunId(String),
    #[error("the other side of the {0} channel is gone")]
    Disconnected(&'static str),
    #[error("{received} of {sent} chunks arrived")]
    Lost { sent: usize, received: usize },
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
    fn send(&mut self, chunk: &[u8]) -> Result<usize, LinkError>;
}

/// Receives encoded chunks.
pub trait ChunkRx {
    /// Waits up to `timeout` for chunks, then hands every chunk that is there to `each`, in
    /// arrival order; returns how many. May return 0 before the timeout.
    fn recv(&mut self, timeout: Duration, each: &mut dyn FnMut(&[u8])) -> Result<usize, LinkError>;
}

/// Publishes encoded weights.
pub trait WeightsTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), LinkError>;
    /// Lets late subscribers see the newest weights (shared memory delivers history only when
    /// the publisher sends or looks for new subscribers); call it while idle.
    fn refresh(&mut self) -> Result<(), LinkError>;
}

/// Receives encoded weights.
pub trait WeightsRx {
    /// The newest weights published since the last call, if any.
    fn newest(&mut self) -> Result<Option<Vec<u8>>, LinkError>;
}

/// Checks a run id: it names shared-memory services, so it is kept to a safe alphabet.
pub fn check_run_id(run: &str) -> Result<(), LinkError> {
    let ok = !run.is_empty()
        && run.len() <= crate::wire::MAX_RUN_ID
        && run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(LinkError::RunId(run.to_string()))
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
