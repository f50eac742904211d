//! The actors' pacing and the learner's grants together, in simulated time (ticks): actors
//! step only what they are granted, chunks that arrive out of order too late to train on are
//! dropped, and the pipeline stays full after a drop (a schedule counted in policy versions
//! stayed one chunk short for the rest of the run, halving `pofd up`'s speed).

use std::time::Instant;

use pofd_actor::runner::Pacing;
use pofd_learner::grants::Granter;

struct Actor {
    id: u32,
    pacing: Pacing,
    next_sequence: u64,
    ticks_per_chunk: u64,
    /// The chunk being stepped: (done at tick, its policy version).
    stepping: Option<(u64, u64)>,
}

struct Outcome {
    stale: u64,
    /// The tick of every update.
    updates: Vec<u64>,
}

/// `speeds[i]` ticks per chunk for actor i, a chunk of `steps` env steps, a batch of `batch`
/// steps, updates of one tick; `late`: (update number, extra ticks) delays the chunk started
/// first by actor 0 after that update.
fn simulate(
    speeds: &[u64],
    steps: usize,
    batch: usize,
    lag: u64,
    updates: usize,
    late: Option<(usize, u64)>,
) -> Outcome {
    let now = Instant::now();
    let mut granter = Granter::new(true);
    granter.set_window(batch, lag);
    let mut actors: Vec<Actor> = speeds
        .iter()
        .enumerate()
        .map(|(i, &ticks_per_chunk)| Actor {
            id: i as u32,
            pacing: Pacing::new(i as u32, true),
            next_sequence: 0,
            ticks_per_chunk,
            stepping: None,
        })
        .collect();
    let (mut version, mut held, mut stale) = (0u64, Vec::<u64>::new(), 0u64);
    let mut updating_until: Option<u64> = None;
    let mut delayed = false;
    let mut done = Vec::new();
    let announce = |granter: &mut Granter, actors: &mut [Actor], version: u64, held: usize| {
        granter.grant(held, now);
        let grants = granter.grants();
        actors
            .iter_mut()
            .for_each(|a| a.pacing.on_announcement(version, &grants));
    };
    announce(&mut granter, &mut actors, 0, 0);
    let mut arrivals: Vec<(u32, u64, u64)> = Vec::new();
    for tick in 0..(updates as u64 * 50) {
        for a in actors.iter_mut() {
            if let Some((_, v)) = a.stepping.filter(|&(at, _)| at <= tick) {
                a.pacing.sent(a.next_sequence);
                arrivals.push((a.id, a.next_sequence, v));
                a.next_sequence += 1;
                a.stepping = None;
            }
            if a.stepping.is_none() && a.pacing.may_send(a.next_sequence) {
                let extra = match late {
                    Some((after, ticks)) if done.len() >= after && a.id == 0 && !delayed => {
                        delayed = true;
                        ticks
                    }
                    _ => 0,
                };
                a.stepping = Some((tick + a.ticks_per_chunk + extra, version));
            }
        }
        if updating_until.is_some_and(|t| t <= tick) {
            updating_until = None;
            version += 1;
            done.push(tick);
            if done.len() == updates {
                break;
            }
            announce(&mut granter, &mut actors, version, held.len() * steps);
        }
        if updating_until.is_none() {
            for (id, sequence, v) in arrivals.drain(..) {
                granter.heard(id, sequence, steps, now);
                if v + lag < version {
                    stale += 1;
                } else {
                    held.push(v);
                }
            }
            if held.len() * steps >= batch {
                held.drain(..batch.div_ceil(steps));
                updating_until = Some(tick + 1);
            } else if granter.grant(held.len() * steps, now) {
                announce(&mut granter, &mut actors, version, held.len() * steps);
            }
        }
    }
    assert_eq!(
        done.len(),
        updates,
        "the learner starved at version {version}"
    );
    Outcome {
        stale,
        updates: done,
    }
}

#[test]
fn actors_step_what_the_learner_trains_on_and_nothing_goes_stale_in_order() {
    for (speeds, steps, batch, lag) in [
        (&[2u64][..], 100, 100, 0),
        (&[2][..], 100, 100, 1),
        (&[2, 2][..], 100, 100, 1),
        (&[2, 2][..], 50, 100, 1),
        (&[3, 3, 3][..], 50, 100, 2),
        (&[4, 4, 4, 4][..], 100, 100, 1),
    ] {
        let out = simulate(speeds, steps, batch, lag, 200, None);
        assert_eq!(
            out.stale, 0,
            "{speeds:?}, chunks of {steps}, batch {batch}, lag {lag}"
        );
    }
}

#[test]
fn a_chunk_dropped_as_stale_leaves_the_pipeline_full() {
    // Two actors of two ticks a chunk, one chunk a batch, lag 1: an update every tick or so.
    // Actor 0's chunk after update 50 is five ticks late: the other actor's later chunk
    // trains first and this one arrives too old.
    let out = simulate(&[2, 2], 100, 100, 1, 300, Some((50, 5)));
    assert!(out.stale >= 1, "the late chunk was dropped");
    let pace =
        |from: usize, to: usize| (out.updates[to] - out.updates[from]) as f64 / (to - from) as f64;
    let (before, after) = (pace(10, 50), pace(100, 299));
    assert!(
        after <= before * 1.05,
        "ticks per update {before:.2} before the drop, {after:.2} after"
    );
}
