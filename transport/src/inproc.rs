//! In-process channels with the shared-memory semantics: a bounded chunk queue that drops the
//! oldest chunk when full, and a newest-value weights slot.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::{ChunkRx, ChunkTx, Error, WeightsRx, WeightsTx};

struct Queue {
    chunks: VecDeque<Vec<u8>>,
    capacity: usize,
    receiver_alive: bool,
}

#[derive(Clone)]
struct Shared(Arc<(Mutex<Queue>, Condvar)>);

/// Clone it for more senders (the gRPC actor service hands one to each stream).
#[derive(Clone)]
pub struct InprocChunkTx(Shared);
pub struct InprocChunkRx(Shared);

/// A chunk channel holding at most `capacity` chunks.
pub fn chunk_channel(capacity: usize) -> (InprocChunkTx, InprocChunkRx) {
    let shared = Shared(Arc::new((
        Mutex::new(Queue {
            chunks: VecDeque::new(),
            capacity: capacity.max(1),
            receiver_alive: true,
        }),
        Condvar::new(),
    )));
    (InprocChunkTx(shared.clone()), InprocChunkRx(shared))
}

impl ChunkTx for InprocChunkTx {
    fn send(&mut self, chunk: &[u8]) -> Result<usize, Error> {
        let (lock, cvar) = &*self.0.0;
        let mut q = lock.lock().expect("chunk queue lock");
        if !q.receiver_alive {
            return Ok(0);
        }
        if q.chunks.len() == q.capacity {
            q.chunks.pop_front();
        }
        q.chunks.push_back(chunk.to_vec());
        cvar.notify_one();
        Ok(1)
    }
}

impl ChunkRx for InprocChunkRx {
    fn recv(&mut self, timeout: Duration, each: &mut dyn FnMut(&[u8])) -> Result<usize, Error> {
        let (lock, cvar) = &*self.0.0;
        let deadline = Instant::now() + timeout;
        let mut q = lock.lock().expect("chunk queue lock");
        while q.chunks.is_empty() {
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            q = cvar.wait_timeout(q, deadline - now).expect("lock").0;
        }
        let taken: Vec<Vec<u8>> = q.chunks.drain(..).collect();
        drop(q);
        for c in &taken {
            each(c);
        }
        Ok(taken.len())
    }
}

impl Drop for InprocChunkRx {
    fn drop(&mut self) {
        let (lock, _) = &*self.0.0;
        if let Ok(mut q) = lock.lock() {
            q.receiver_alive = false;
        }
    }
}

#[derive(Default)]
struct Slot {
    weights: Option<Arc<Vec<u8>>>,
    generation: u64,
}

pub struct InprocWeightsTx(Arc<Mutex<Slot>>);

pub struct InprocWeightsRx {
    slot: Arc<Mutex<Slot>>,
    seen: u64,
}

/// A weights slot and a factory of subscribers to it.
#[derive(Clone)]
pub struct WeightsHub(Arc<Mutex<Slot>>);

pub fn weights_channel() -> (InprocWeightsTx, WeightsHub) {
    let slot = Arc::new(Mutex::new(Slot::default()));
    (InprocWeightsTx(slot.clone()), WeightsHub(slot))
}

impl WeightsHub {
    pub fn subscribe(&self) -> InprocWeightsRx {
        InprocWeightsRx {
            slot: self.0.clone(),
            seen: 0,
        }
    }
}

impl WeightsTx for InprocWeightsTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), Error> {
        let mut s = self.0.lock().expect("weights lock");
        s.weights = Some(Arc::new(weights.to_vec()));
        s.generation += 1;
        Ok(())
    }

    fn refresh(&mut self) -> Result<(), Error> {
        Ok(())
    }
}

impl WeightsRx for InprocWeightsRx {
    fn newest(&mut self) -> Result<Option<Vec<u8>>, Error> {
        let s = self.slot.lock().expect("weights lock");
        if s.generation == self.seen {
            return Ok(None);
        }
        self.seen = s.generation;
        Ok(s.weights.as_ref().map(|w| w.to_vec()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chunk_queue_drops_the_oldest_and_the_weights_slot_keeps_the_newest() {
        let (mut tx, mut rx) = chunk_channel(2);
        for i in 0..3u8 {
            assert_eq!(tx.send(&[i]).unwrap(), 1);
        }
        let mut got = Vec::new();
        rx.recv(Duration::from_millis(10), &mut |c| got.push(c[0]))
            .unwrap();
        assert_eq!(got, [1, 2]);
        assert_eq!(rx.recv(Duration::from_millis(5), &mut |_| {}).unwrap(), 0);
        drop(rx);
        assert_eq!(tx.send(&[9]).unwrap(), 0, "nobody listens");

        let (mut wtx, hub) = weights_channel();
        let mut early = hub.subscribe();
        assert_eq!(early.newest().unwrap(), None);
        wtx.publish(b"v1").unwrap();
        wtx.publish(b"v2").unwrap();
        let mut late = hub.subscribe();
        assert_eq!(early.newest().unwrap().as_deref(), Some(&b"v2"[..]));
        assert_eq!(early.newest().unwrap(), None);
        assert_eq!(late.newest().unwrap().as_deref(), Some(&b"v2"[..]));
    }
}
