//! What the learner loop does with chunks it cannot trust, over real iceoryx2 shared memory:
//! wrong headers, wrong sizes, non-finite values, another run or env, too old, of a policy the
//! learner never had, paid by another reward. Each is dropped and counted; only the good
//! chunks are trained on.

use std::cell::Cell;
use std::time::{Duration, Instant};

use pofd_actor::VecEnv;
use pofd_actor::rollout::Rollout;
use pofd_core::chunk::Chunk;
use pofd_core::sparse::SparseSpec;
use pofd_core::wire::{self, ChunkHeader};
use pofd_learner::runner::{Gatherer, Hooks, Intake};
use pofd_learner::{Learner, TrainConfig};
use pofd_transport::ChunkTx;
use pofd_transport::shm::{ShmChunkRx, ShmChunkTx, ShmWeightsTx};

fn header(run: &str, env: &str) -> ChunkHeader {
    ChunkHeader {
        run_id: run.into(),
        env_id: env.into(),
        sparse: None,
    }
}

/// Sends until the learner's subscriber is connected (iceoryx2 drops samples sent before).
fn send(tx: &mut ShmChunkTx, bytes: &[u8]) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while tx.send(bytes).unwrap() == 0 {
        assert!(Instant::now() < deadline, "no subscriber");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A CartPole learner whose batch is one 32-step chunk of 2 envs; `toml` goes before the
/// `[ppo]` table.
fn cartpole_learner(toml: &str) -> Learner {
    let toml = format!("{toml}[ppo]\nrollout_steps = 32\nminibatch = 64\n");
    let config = TrainConfig {
        envs: 2,
        ..TrainConfig::from_toml(&toml).unwrap()
    };
    Learner::new(config.check().unwrap(), None).unwrap()
}

/// The learner's ends of run `run` over shared memory: chunks in, announcements out.
fn learner_ends(run: &str, learner: &Learner) -> (ShmChunkRx, ShmWeightsTx) {
    let rx = ShmChunkRx::open(run).unwrap();
    let weights_len = pofd_core::grant::max_len(learner.weights().to_bytes().len());
    (rx, ShmWeightsTx::open(run, weights_len).unwrap())
}

/// Runs the learner loop until one more update.
fn one_iteration(
    learner: &mut Learner,
    gatherer: &mut Gatherer,
    rx: &mut ShmChunkRx,
    weights: &mut ShmWeightsTx,
) -> Intake {
    let target = learner.iteration() + 1;
    let done = Cell::new(false);
    let deadline = Instant::now() + Duration::from_secs(20);
    let stop = || done.get() || Instant::now() > deadline;
    pofd_learner::runner::run(
        learner,
        gatherer,
        rx,
        weights,
        Hooks {
            on_iteration: &mut |l, _, _| {
                done.set(l.iteration() >= target);
                Ok(())
            },
            stop: &stop,
        },
    )
    .unwrap()
}

#[test]
fn bad_foreign_and_stale_chunks_are_dropped_and_counted_and_good_ones_train() {
    let run = format!("intake-{}", std::process::id());
    let mut learner = cartpole_learner("");
    let env = "CartPole-v1";
    let mut rollout = Rollout::new(VecEnv::new(env, None, 2).unwrap(), 0, 0).unwrap();
    let collect = |rollout: &mut Rollout, learner: &Learner, version: u64| -> Chunk {
        let w = learner.weights();
        rollout
            .collect(&w.agent, &w.normalizer, version, 32)
            .unwrap()
    };
    let (mut rx, mut weights) = learner_ends(&run, &learner);
    let mut tx = ShmChunkTx::open(&run, 0, wire::encoded_len(32, 2, 4, 1)).unwrap();
    let mut gatherer = Gatherer::new(&run, env, None, 0);

    let good = collect(&mut rollout, &learner, 0);
    let bytes = wire::encode(&header(&run, env), &good);
    send(&mut tx, b"not a chunk at all");
    send(&mut tx, &bytes[..bytes.len() - 9]); // wrong sizes
    let mut nan = good.clone();
    nan.obs[5] = f32::NAN;
    send(&mut tx, &wire::encode(&header(&run, env), &nan));
    send(&mut tx, &wire::encode(&header("another-run", env), &good));
    send(&mut tx, &wire::encode(&header(&run, "Pendulum-v1"), &good));
    send(&mut tx, &bytes);
    let intake = one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    assert_eq!(learner.iteration(), 1, "the good chunk trained: {intake:?}");
    assert_eq!((intake.invalid, intake.foreign, intake.accepted), (3, 2, 1));
    assert!(
        gatherer
            .last_refusal
            .as_deref()
            .unwrap()
            .contains("Pendulum-v1"),
        "{:?}",
        gatherer.last_refusal
    );

    // With max lag 0, a chunk that acted with version 0 is too old for version 1.
    let stale = collect(&mut rollout, &learner, 0);
    let fresh = collect(&mut rollout, &learner, 1);
    send(&mut tx, &wire::encode(&header(&run, env), &stale));
    send(&mut tx, &wire::encode(&header(&run, env), &fresh));
    let intake = one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    assert_eq!(learner.iteration(), 2);
    assert_eq!((intake.stale, intake.accepted), (1, 2));
    assert!((intake.stale_fraction() - 1.0 / 3.0).abs() < 1e-12);
    let by_actor: Vec<(u32, u64)> = gatherer
        .stale_by_actor
        .iter()
        .map(|(&a, &n)| (a, n))
        .collect();
    assert_eq!(by_actor, [(0, 1)], "the stale chunk was actor 0's");

    // A chunk of a version the learner never made (a killed learner's, lost with it: this
    // one went on from an older checkpoint) is refused; the next good one trains.
    let lost = collect(&mut rollout, &learner, 7);
    let fresh = collect(&mut rollout, &learner, 2);
    send(&mut tx, &wire::encode(&header(&run, env), &lost));
    send(&mut tx, &wire::encode(&header(&run, env), &fresh));
    let intake = one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    assert_eq!(learner.iteration(), 3);
    assert_eq!((intake.ahead, intake.accepted), (1, 3));
    let refusal = gatherer.last_refusal.as_deref().unwrap();
    assert!(
        refusal.contains("version 7") && refusal.contains("at version 2"),
        "{refusal}"
    );
}

#[test]
fn chunks_paid_by_another_reward_are_refused_and_counted_never_trained_on() {
    let run = format!("intake-sparse-{}", std::process::id());
    let mut learner = cartpole_learner("sparse = \"survival:200\"\n");
    let env = "CartPole-v1";
    let ours: SparseSpec = "survival:200".parse().unwrap();
    let other: SparseSpec = "survival:20".parse().unwrap();
    let w = learner.weights();
    let collect = |spec: Option<&SparseSpec>| -> Chunk {
        let mut rollout = Rollout::new(VecEnv::new(env, spec, 2).unwrap(), 0, 0).unwrap();
        rollout.collect(&w.agent, &w.normalizer, 0, 32).unwrap()
    };
    let (good, elsewhere, dense) = (collect(Some(&ours)), collect(Some(&other)), collect(None));
    let paid = |spec: Option<&SparseSpec>| ChunkHeader {
        sparse: spec.map(ToString::to_string),
        ..header(&run, env)
    };

    // The learner itself refuses a sparse run's chunk without its sparse column.
    let err = learner.update(std::slice::from_ref(&dense)).unwrap_err();
    assert!(err.to_string().contains("without a sparse column"), "{err}");
    assert_eq!(learner.iteration(), 0);

    let (mut rx, mut weights) = learner_ends(&run, &learner);
    let mut tx = ShmChunkTx::open(&run, 0, wire::encoded_len(32, 2, 4, 1)).unwrap();
    let mut gatherer = Gatherer::new(&run, env, Some(&ours), 0);
    send(&mut tx, &wire::encode(&paid(Some(&other)), &elsewhere));
    send(&mut tx, &wire::encode(&paid(None), &dense));
    send(&mut tx, &wire::encode(&paid(Some(&ours)), &good));
    let intake = one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    assert_eq!(learner.iteration(), 1, "the good chunk trained: {intake:?}");
    assert_eq!(
        (intake.other_reward, intake.foreign, intake.accepted),
        (2, 0, 1)
    );
    let refusal = gatherer.last_refusal.as_deref().unwrap();
    assert!(
        refusal.contains("dense reward alone") && refusal.contains("survival:200"),
        "{refusal}"
    );
}

#[test]
fn a_chunk_of_older_weights_that_arrives_late_is_trained_on_before_it_grows_too_old() {
    let run = format!("intake-order-{}", std::process::id());
    let mut learner = cartpole_learner("");
    let env = "CartPole-v1";
    let (mut rx, mut weights) = learner_ends(&run, &learner);
    let mut gatherer = Gatherer::new(&run, env, None, 1);
    // Two actors: each chunk is one batch.
    let mut actors: Vec<(Rollout, ShmChunkTx)> = (0..2)
        .map(|i| {
            let rollout = Rollout::new(VecEnv::new(env, None, 2).unwrap(), i, i as u32).unwrap();
            let tx = ShmChunkTx::open(&run, i as u32, wire::encoded_len(32, 2, 4, 1)).unwrap();
            (rollout, tx)
        })
        .collect();
    let mut step = |i: usize, learner: &Learner| {
        let w = learner.weights();
        let (rollout, tx) = &mut actors[i];
        let chunk = rollout
            .collect(&w.agent, &w.normalizer, w.version, 32)
            .unwrap();
        send(tx, &wire::encode(&header(&run, env), &chunk));
    };
    step(0, &learner);
    one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    // Actor 1 stepped with version 0 but is slow; actor 0's chunk of version 1 comes first.
    let w0 = learner.weights();
    step(0, &learner);
    let (rollout, tx) = &mut actors[1];
    let late = rollout.collect(&w0.agent, &w0.normalizer, 0, 32).unwrap();
    send(tx, &wire::encode(&header(&run, env), &late));
    // Wait until both are there, so that one receive offers both.
    std::thread::sleep(Duration::from_millis(100));
    one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    let intake = one_iteration(&mut learner, &mut gatherer, &mut rx, &mut weights);
    assert_eq!(learner.iteration(), 3);
    assert_eq!(
        (intake.accepted, intake.stale),
        (3, 0),
        "version 0's chunk trained at version 1, version 1's at version 2"
    );
}

#[test]
fn lost_chunks_are_counted_from_the_first_one_this_learner_heard() {
    // A restarted learner first hears an actor at its 5th chunk: the four before went to its
    // predecessor, not lost; a gap after that is.
    let (run, env) = ("intake-lost", "CartPole-v1");
    let learner = cartpole_learner("");
    let w = learner.weights();
    let mut rollout = Rollout::new(VecEnv::new(env, None, 2).unwrap(), 0, 3).unwrap();
    let chunks: Vec<Chunk> = (0..8)
        .map(|_| rollout.collect(&w.agent, &w.normalizer, 0, 32).unwrap())
        .collect();
    let mut gatherer = Gatherer::new(run, env, None, 1);
    for i in [4, 5, 7] {
        gatherer.offer(&wire::encode(&header(run, env), &chunks[i]), 0);
    }
    assert_eq!((gatherer.intake.accepted, gatherer.intake.lost), (3, 1));
}
