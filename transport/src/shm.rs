//! iceoryx2 shared memory: one host, many processes.
//!
//! Services of run R: `pofd/R/chunks` (publish-subscribe of byte slices, actors -> learner),
//! `pofd/R/chunks-ready` (event: an actor sent a chunk, so the learner sleeps instead of
//! polling) and `pofd/R/weights` (publish-subscribe with history 1, learner -> actors).
//! Two runs on one host never share a service.
//!
//! The pitfalls of iceoryx2 seen on this machine kind, and what is done:
//! - A sample sent before the subscriber has connected reaches nobody; `send` reports how many
//!   it reached, and [`ShmChunkTx::send`] returns it so the actor can keep the chunk and retry.
//! - `Listener::timed_wait` can return early with no event; [`ShmChunkRx::recv`] never assumes
//!   that a wake-up means a chunk.
//! - A publisher that retries until delivered blocks forever on a dead subscriber's full
//!   buffer: chunks use safe overflow (the oldest unread chunk is overwritten), so a publisher
//!   never blocks; the learner counts the gaps in sequence numbers.
//! - The data segment is subscribers x buffer x largest slice; a loan above the initial size
//!   needs a growing allocation strategy: slices start at the configured chunk size and grow
//!   by powers of two.
//! - History reaches a late subscriber only when the publisher sends or updates its
//!   connections: [`WeightsTx::refresh`] updates them.
//! - Dead nodes leave files in /dev/shm and /tmp/iceoryx2: [`remove_stale`] runs at start-up.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::{ChunkRx, ChunkTx, Error, WeightsRx, WeightsTx, check_run_id};

type Ipc = ipc::Service;

/// Chunks an actor may have in flight to the learner before the oldest is overwritten.
pub const CHUNK_BUFFER: usize = 16;
/// Actors (publishers) per run.
pub const MAX_ACTORS: usize = 128;

fn shm<E: std::fmt::Debug>(what: &'static str) -> impl Fn(E) -> Error {
    move |e| Error::Shm {
        what,
        detail: format!("{e:?}"),
    }
}

/// iceoryx2 warns on stdout about things that are normal here (no config file).
fn quiet_logs() {
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| set_log_level(LogLevel::Error));
}

fn node(role: &str, run: &str) -> Result<Node<Ipc>, Error> {
    check_run_id(run)?;
    // iceoryx2 warns on stderr that it runs without a config file; that is the intent.
    quiet_logs();
    let name: NodeName = format!("pofd-{role}-{run}")
        .as_str()
        .try_into()
        .map_err(shm("node name"))?;
    NodeBuilder::new()
        .name(&name)
        // pofd handles SIGINT/SIGTERM itself (graceful shutdown, supervisors).
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(shm("node"))
}

fn service_name(run: &str, what: &str) -> Result<ServiceName, Error> {
    format!("pofd/{run}/{what}")
        .as_str()
        .try_into()
        .map_err(shm("service name"))
}

/// Removes what dead pofd processes (or any dead iceoryx2 node) left behind; returns how
/// many dead nodes were cleaned.
pub fn remove_stale() -> Result<usize, Error> {
    quiet_logs();
    let mut dead = Vec::new();
    Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(shm("node list"))?;
    let n = dead.len();
    for view in dead {
        // Another process may be cleaning the same node; that is fine.
        let _ = view.try_remove_stale_resources();
    }
    Ok(n)
}

/// The names of run `run`'s services that exist now (none once the run has ended and its
/// dead nodes are cleaned).
pub fn services_of(run: &str) -> Result<Vec<String>, Error> {
    quiet_logs();
    let prefix = format!("pofd/{run}/");
    let mut names = Vec::new();
    iceoryx2::service::ipc::Service::list(Config::global_config(), |service| {
        let name = service.static_details.name().to_string();
        if name.starts_with(&prefix) {
            names.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(shm("service list"))?;
    Ok(names)
}

type ChunkService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], ()>;

fn chunk_service(node: &Node<Ipc>, run: &str) -> Result<ChunkService, Error> {
    node.service_builder(&service_name(run, "chunks")?)
        .publish_subscribe::<[u8]>()
        .max_publishers(MAX_ACTORS)
        .max_subscribers(2)
        .max_nodes(MAX_ACTORS + 4)
        .subscriber_max_buffer_size(CHUNK_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(shm("chunk service"))
}

fn ready_event(
    node: &Node<Ipc>,
    run: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, Error> {
    node.service_builder(&service_name(run, "chunks-ready")?)
        .event()
        .max_notifiers(MAX_ACTORS)
        .max_listeners(2)
        .max_nodes(MAX_ACTORS + 4)
        .open_or_create()
        .map_err(shm("chunk event"))
}

/// An actor's end of the chunk service.
pub struct ShmChunkTx {
    publisher: Publisher<Ipc, [u8], ()>,
    notifier: Notifier<Ipc>,
    _node: Node<Ipc>,
}

impl ShmChunkTx {
    /// `chunk_bytes`: the expected encoded chunk size (segments are sized for it and grow).
    pub fn open(run: &str, actor: u32, chunk_bytes: usize) -> Result<ShmChunkTx, Error> {
        let node = node(&format!("actor{actor}"), run)?;
        let service = chunk_service(&node, run)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(chunk_bytes.max(1024))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(shm("chunk publisher"))?;
        let notifier = ready_event(&node, run)?
            .notifier_builder()
            .create()
            .map_err(shm("chunk notifier"))?;
        Ok(ShmChunkTx {
            publisher,
            notifier,
            _node: node,
        })
    }
}

impl ChunkTx for ShmChunkTx {
    fn send(&mut self, chunk: &[u8]) -> Result<usize, Error> {
        if chunk.len() > pofd_core::wire::MAX_CHUNK_BYTES {
            return Err(Error::TooLarge {
                what: "chunk",
                len: chunk.len(),
                max: pofd_core::wire::MAX_CHUNK_BYTES,
            });
        }
        self.publisher
            .update_connections()
            .map_err(shm("chunk connections"))?;
        let sample = self
            .publisher
            .loan_slice_uninit(chunk.len())
            .map_err(shm("chunk loan"))?;
        let reached = sample
            .write_from_slice(chunk)
            .send()
            .map_err(shm("chunk send"))?;
        if reached > 0 {
            self.notifier.notify().map_err(shm("chunk notify"))?;
        }
        Ok(reached)
    }
}

/// The learner's end of the chunk service.
pub struct ShmChunkRx {
    subscriber: Subscriber<Ipc, [u8], ()>,
    listener: Listener<Ipc>,
    _node: Node<Ipc>,
}

impl ShmChunkRx {
    pub fn open(run: &str) -> Result<ShmChunkRx, Error> {
        let node = node("learner", run)?;
        let subscriber = chunk_service(&node, run)?
            .subscriber_builder()
            .create()
            .map_err(shm("chunk subscriber"))?;
        let listener = ready_event(&node, run)?
            .listener_builder()
            .create()
            .map_err(shm("chunk listener"))?;
        Ok(ShmChunkRx {
            subscriber,
            listener,
            _node: node,
        })
    }

    fn drain(&mut self, each: &mut dyn FnMut(&[u8])) -> Result<usize, Error> {
        let mut n = 0;
        while let Some(sample) = self.subscriber.receive().map_err(shm("chunk receive"))? {
            // Decoded straight from shared memory: the sample is the chunk.
            each(sample.payload());
            n += 1;
        }
        Ok(n)
    }
}

impl ChunkRx for ShmChunkRx {
    fn recv(&mut self, timeout: Duration, each: &mut dyn FnMut(&[u8])) -> Result<usize, Error> {
        let deadline = Instant::now() + timeout;
        loop {
            let n = self.drain(each)?;
            if n > 0 {
                return Ok(n);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            // Woken by an actor's notify, by the timeout, or (spuriously) early: drain again
            // either way.
            self.listener
                .timed_wait(|_| {}, deadline - now)
                .map_err(shm("chunk wait"))?;
        }
    }
}

fn weights_service(
    node: &Node<Ipc>,
    run: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], ()>, Error> {
    node.service_builder(&service_name(run, "weights")?)
        .publish_subscribe::<[u8]>()
        .max_publishers(2)
        .max_subscribers(MAX_ACTORS)
        .max_nodes(MAX_ACTORS + 4)
        .subscriber_max_buffer_size(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(shm("weights service"))
}

/// The learner's end of the weights service.
pub struct ShmWeightsTx {
    publisher: Publisher<Ipc, [u8], ()>,
    _node: Node<Ipc>,
}

impl ShmWeightsTx {
    pub fn open(run: &str, weights_bytes: usize) -> Result<ShmWeightsTx, Error> {
        let node = node("learner-weights", run)?;
        let publisher = weights_service(&node, run)?
            .publisher_builder()
            .initial_max_slice_len(weights_bytes.max(1024))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(shm("weights publisher"))?;
        Ok(ShmWeightsTx {
            publisher,
            _node: node,
        })
    }
}

impl WeightsTx for ShmWeightsTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), Error> {
        self.publisher
            .update_connections()
            .map_err(shm("weights connections"))?;
        let sample = self
            .publisher
            .loan_slice_uninit(weights.len())
            .map_err(shm("weights loan"))?;
        sample
            .write_from_slice(weights)
            .send()
            .map_err(shm("weights send"))?;
        Ok(())
    }

    fn refresh(&mut self) -> Result<(), Error> {
        self.publisher
            .update_connections()
            .map_err(shm("weights connections"))
    }
}

/// An actor's end of the weights service.
pub struct ShmWeightsRx {
    subscriber: Subscriber<Ipc, [u8], ()>,
    _node: Node<Ipc>,
}

impl ShmWeightsRx {
    pub fn open(run: &str, actor: u32) -> Result<ShmWeightsRx, Error> {
        let node = node(&format!("actor{actor}-weights"), run)?;
        let subscriber = weights_service(&node, run)?
            .subscriber_builder()
            .create()
            .map_err(shm("weights subscriber"))?;
        Ok(ShmWeightsRx {
            subscriber,
            _node: node,
        })
    }
}

impl WeightsRx for ShmWeightsRx {
    fn newest(&mut self) -> Result<Option<Vec<u8>>, Error> {
        let mut newest = None;
        while let Some(sample) = self.subscriber.receive().map_err(shm("weights receive"))? {
            newest = Some(sample.payload().to_vec());
        }
        Ok(newest)
    }
}
