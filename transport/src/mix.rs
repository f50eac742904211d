//! Several transports as one: a learner hears shared-memory and gRPC actors in one run.

use std::time::{Duration, Instant};

use crate::{ChunkRx, Error, WeightsTx};

/// Chunks from every receiver, polled in turn in short waits until `timeout`.
pub struct MergedRx(pub Vec<Box<dyn ChunkRx>>);

/// How long one receiver is waited on before the next is looked at.
const SLICE: Duration = Duration::from_millis(2);

impl ChunkRx for MergedRx {
    fn recv(&mut self, timeout: Duration, each: &mut dyn FnMut(&[u8])) -> Result<usize, Error> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut n = 0;
            for rx in &mut self.0 {
                n += rx.recv(Duration::ZERO, each)?;
            }
            let now = Instant::now();
            if n > 0 || now >= deadline {
                return Ok(n);
            }
            // Block on the first (the shared-memory one wakes on an event), briefly.
            if let Some(first) = self.0.first_mut() {
                let n = first.recv(SLICE.min(deadline - now), each)?;
                if n > 0 {
                    return Ok(n);
                }
            }
        }
    }
}

/// Weights published to every transmitter.
pub struct FanoutTx(pub Vec<Box<dyn WeightsTx>>);

impl WeightsTx for FanoutTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), Error> {
        self.0.iter_mut().try_for_each(|tx| tx.publish(weights))
    }

    fn refresh(&mut self) -> Result<(), Error> {
        self.0.iter_mut().try_for_each(|tx| tx.refresh())
    }
}
