//! The actors' pacing and the learner's grants together, in simulated time (ticks): actors
//! step only what they are granted, chunks that arrive out of order too late to train on are
//! dropped, and the pipeline stays full after a drop (a schedule counted in policy versions
//! stayed one chunk short for the rest of the run, halving `pofd up`'s speed).

use std::time::{Duration, Instant};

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
    // A tick is 10 ms to the granter: a grant unanswered for 100 ticks is revoked.
    let start = Instant::now();
    let at = |tick: u64| start + Duration::from_millis(10 * tick);
    let mut granter = Granter::new(false);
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
    let announce =
        |granter: &mut Granter, actors: &mut [Actor], version: u64, held: usize, tick: u64| {
            granter.grant(held, version, at(tick));
            let grants = granter.grants();
            actors
                .iter_mut()
                .for_each(|a| a.pacing.on_announcement(version, &grants));
        };
    announce(&mut granter, &mut actors, 0, 0, 0);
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
            announce(&mut granter, &mut actors, version, held.len() * steps, tick);
        }
        if updating_until.is_none() {
            for (id, sequence, v) in arrivals.drain(..) {
                granter.heard(id, sequence, steps, at(tick));
                if v + lag < version {
                    stale += 1;
                } else {
                    held.push(v);
                }
            }
            if held.len() * steps >= batch && !granter.must_wait(version) {
                // The oldest policy's chunks first, as the learner takes them.
                held.sort();
                held.drain(..batch.div_ceil(steps));
                updating_until = Some(tick + 1);
            } else if granter.grant(held.len() * steps, version, at(tick)) {
                announce(&mut granter, &mut actors, version, held.len() * steps, tick);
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

/// Ticks per update from update `from` to update `to`.
fn pace(out: &Outcome, from: usize, to: usize) -> f64 {
    (out.updates[to] - out.updates[from]) as f64 / (to - from) as f64
}

/// The pace over the updates `after` is within 5% of the pace over `before` (the late chunk
/// came between them).
fn assert_pace_kept(out: &Outcome, before: (usize, usize), after: (usize, usize)) {
    let (before, after) = (pace(out, before.0, before.1), pace(out, after.0, after.1));
    assert!(
        after <= before * 1.05,
        "ticks per update {before:.2} before the late chunk, {after:.2} after"
    );
}

#[test]
fn a_late_chunk_is_waited_for_not_simulated_for_nothing() {
    // Two actors of two ticks a chunk, one chunk a batch, lag 1: an update every tick or so.
    // Actor 0's chunk after update 50 is five ticks late: training the other actor's later
    // chunks first would make it too old, so the learner waits for it.
    let out = simulate(&[2, 2], 100, 100, 1, 300, Some((50, 5)));
    assert_eq!(out.stale, 0, "the late chunk was trained on");
    assert_pace_kept(&out, (10, 50), (100, 299));
}

#[test]
fn a_chunk_late_past_its_grant_is_dropped_and_the_pipeline_stays_full() {
    // Three seconds late: its grant is revoked after one (the learner stops waiting), the
    // other actor trains on alone, the chunk arrives too old and is dropped; then actor 0 is
    // granted again and the pace is what it was.
    let out = simulate(&[2, 2], 100, 100, 1, 600, Some((50, 300)));
    assert!(out.stale >= 1, "the late chunk was dropped");
    assert_pace_kept(&out, (10, 50), (400, 599));
}

#[test]
fn a_slower_actor_neither_wastes_chunks_nor_holds_the_others_back() {
    // The slower actor first. Its chunks are all trained on (the learner waits for one it
    // would otherwise leave behind), and it is granted only what it delivers about as soon
    // as the others would: the learner goes about as fast as with the other actors alone
    // (at most 8% slower in these cases, often faster).
    for (speeds, steps, batch, lag) in [
        (&[3u64, 2][..], 100, 100, 1),
        (&[5, 2][..], 100, 100, 1),
        (&[4, 2][..], 100, 100, 1),
        (&[5, 2][..], 50, 100, 1),
        (&[7, 3][..], 50, 100, 1),
        (&[3, 2][..], 50, 200, 1),
        (&[6, 4, 4][..], 50, 100, 1),
        (&[6, 2, 2][..], 100, 100, 2),
    ] {
        let case = format!("{speeds:?}, chunks of {steps}, batch {batch}, lag {lag}");
        let out = simulate(speeds, steps, batch, lag, 300, None);
        let others = simulate(&speeds[1..], steps, batch, lag, 300, None);
        let (with, without) = (pace(&out, 50, 299), pace(&others, 50, 299));
        assert_eq!(out.stale, 0, "{case}");
        assert!(
            with <= without * 1.1,
            "{case}: ticks per update {with:.2}, {without:.2} without the slower actor"
        );
    }
}
