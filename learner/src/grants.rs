//! The learner's side of flow control ([`pofd_core::grant`]): which chunks each actor may
//! simulate next. The learner holds some steps (chunks that arrived, not yet trained on) and
//! has granted others that have not arrived; together they stay within a window of
//! `(1 + max_lag)` batches, so every granted chunk arrives in time to be trained on (when
//! chunks arrive in the order they were granted). A chunk dropped or lost on the way frees
//! its room at once; a surplus (a late chunk after its grant was revoked) fills the window
//! and drains.
//!
//! A grant remembers the policy version it was announced with, the oldest weights its chunk
//! can be simulated with. While a grant that one more update would make too old is
//! unanswered, the learner waits for it ([`Granter::must_wait`]) instead of training on the
//! other actors' newer chunks: a slow actor (one sharing its core with the learner) costs
//! the others an idle wait, not a chunk simulated for nothing. So that the wait is short,
//! room goes to the actor whose chunk would arrive soonest (from its recent chunk times and
//! what it was granted before), round robin among equals: a slower actor is granted less.
//! A newcomer is taken to be as fast as the fastest, and an actor left without a grant for
//! a second goes first, so that none is starved by an estimate it cannot correct.
//!
//! An actor the learner has not heard from is not listed; it sends one chunk, which makes it
//! known. A grant not answered within a patience (four of the actor's recent chunk times, at
//! least a second) is revoked and the actor gets no more until it is heard again: a dead
//! actor never holds the run's window.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use pofd_core::grant::{Grant, MAX_GRANTS};

/// The shortest patience before a grant is revoked.
const MIN_PATIENCE: Duration = Duration::from_secs(1);
/// The longest first estimate of an actor's chunk time.
const MAX_FIRST_ESTIMATE: Duration = Duration::from_secs(10);
/// An actor not heard for this long is forgotten (it is gone; if not, its next chunk makes
/// it known again), so that actors that come and go do not grow the announcement.
const FORGET_AFTER: Duration = Duration::from_secs(600);

#[derive(Debug)]
struct Actor {
    /// One past the newest sequence number heard.
    heard: u64,
    /// Granted sequence numbers end here.
    until: u64,
    /// The policy version announced with each unanswered grant, `heard..until` in order.
    granted_at: VecDeque<u64>,
    /// Env steps of its chunks.
    steps: usize,
    /// Since when its oldest unanswered grant has waited.
    waiting_since: Option<Instant>,
    /// Smoothed time from a grant to its chunk.
    chunk_time: Duration,
    /// Its last grant, in grant order (round robin among equal deliveries).
    last_granted: u64,
    /// A grant of it was revoked: none until it is heard again.
    suspect: bool,
    last_heard: Instant,
}

impl Actor {
    fn unanswered(&self) -> u64 {
        self.until.saturating_sub(self.heard)
    }

    /// When a chunk granted now would arrive: after those it was granted before, a chunk
    /// time each, from when it started on the oldest (an actor late with that one is taken
    /// to be at least as slow as it has been late).
    fn delivery(&self, now: Instant) -> Instant {
        let since = self.waiting_since.unwrap_or(now);
        let chunk_time = self.chunk_time.max(now.saturating_duration_since(since));
        since + chunk_time * (self.unanswered() as u32 + 1)
    }

    /// Nothing granted for over [`MIN_PATIENCE`] since it was last heard: it goes first, so
    /// that a slow estimate (one long chunk) is measured again, not kept for good.
    fn starved(&self, now: Instant) -> bool {
        self.unanswered() == 0 && now.saturating_duration_since(self.last_heard) > MIN_PATIENCE
    }

    fn patience(&self) -> Duration {
        (4 * self.chunk_time).max(MIN_PATIENCE)
    }
}

/// Grants for one learner's actors.
#[derive(Debug)]
pub struct Granter {
    /// Steps held and granted at most.
    window: usize,
    max_lag: u64,
    /// Never revokes (in process, where nothing is lost: a grant unanswered is an actor
    /// still stepping).
    lossless: bool,
    actors: BTreeMap<u32, Actor>,
    granted: u64,
    started: Instant,
    changed: bool,
}

impl Granter {
    pub fn new(lossless: bool) -> Granter {
        Granter {
            window: 0,
            max_lag: 0,
            lossless,
            actors: BTreeMap::new(),
            granted: 0,
            started: Instant::now(),
            changed: false,
        }
    }

    /// The window: `(1 + max_lag)` batches of `batch` env steps.
    pub fn set_window(&mut self, batch: usize, max_lag: u64) {
        self.window = batch * (1 + max_lag as usize);
        self.max_lag = max_lag;
    }

    /// Whether an update now, at policy `version`, would make an unanswered grant's chunk
    /// too old to train on: one announced with weights `version - max_lag` (its chunk may
    /// be of newer weights, if the actor was busy when the grant came; waiting for it then
    /// costs an idle wait, never a chunk). A revoked grant no longer holds the learner.
    pub fn must_wait(&self, version: u64) -> bool {
        self.actors
            .values()
            .filter_map(|a| a.granted_at.front())
            .any(|&g| g + self.max_lag == version)
    }

    /// A chunk of this run arrived from `actor_id` (trained on or not: it answered a grant).
    pub fn heard(&mut self, actor_id: u32, sequence: u64, steps: usize, now: Instant) {
        if self.actors.len() >= MAX_GRANTS && !self.actors.contains_key(&actor_id) {
            // More actors than an announcement lists: this one's chunks still train, it just
            // is not granted any (it sends one chunk a second as an unknown actor does).
            return;
        }
        if !self.actors.contains_key(&actor_id) {
            // A newcomer is taken to be as fast as the fastest actor known (so that it is
            // granted work and its own time measured); the first of all, as the time the run
            // has taken.
            let chunk_time = self
                .actors
                .values()
                .map(|a| a.chunk_time)
                .min()
                .unwrap_or_else(|| {
                    now.saturating_duration_since(self.started)
                        .min(MAX_FIRST_ESTIMATE)
                });
            let newcomer = Actor {
                heard: sequence,
                until: sequence,
                granted_at: VecDeque::new(),
                steps,
                waiting_since: None,
                chunk_time,
                last_granted: 0,
                suspect: false,
                last_heard: now,
            };
            self.actors.insert(actor_id, newcomer);
            self.changed = true;
        }
        let actor = self
            .actors
            .get_mut(&actor_id)
            .expect("known or inserted above");
        actor.last_heard = now;
        if sequence < actor.heard {
            // Sequences start over: the actor was restarted; what it was granted is gone.
            actor.until = sequence;
            actor.granted_at.clear();
            actor.waiting_since = None;
            self.changed = true;
        }
        if let Some(since) = actor.waiting_since {
            actor.chunk_time = (actor.chunk_time * 3 + now.saturating_duration_since(since)) / 4;
        }
        let answered = (sequence + 1).saturating_sub(actor.heard) as usize;
        actor
            .granted_at
            .drain(..answered.min(actor.granted_at.len()));
        actor.heard = sequence + 1;
        actor.until = actor.until.max(actor.heard);
        actor.steps = steps;
        actor.waiting_since = (actor.unanswered() > 0).then_some(now);
        if actor.suspect {
            actor.suspect = false;
            self.changed = true;
        }
    }

    /// Revokes grants unanswered past their patience and hands out the room left beside
    /// `held` steps, to be announced with weights of `version`; whether the grants changed
    /// since the last [`Granter::grants`].
    pub fn grant(&mut self, held: usize, version: u64, now: Instant) -> bool {
        let before = self.actors.len();
        self.actors
            .retain(|_, a| now.saturating_duration_since(a.last_heard) < FORGET_AFTER);
        self.changed |= self.actors.len() != before;
        if !self.lossless {
            for actor in self.actors.values_mut() {
                let late = actor
                    .waiting_since
                    .is_some_and(|since| now.saturating_duration_since(since) > actor.patience());
                if late {
                    actor.until = actor.heard;
                    actor.granted_at.clear();
                    actor.waiting_since = None;
                    actor.suspect = true;
                    self.changed = true;
                }
            }
        }
        let granted: usize = self
            .actors
            .values()
            .map(|a| a.unanswered() as usize * a.steps)
            .sum();
        let mut room = self.window as i64 - (held + granted) as i64;
        while room > 0 {
            let Some(actor) = self
                .actors
                .values_mut()
                .filter(|a| !a.suspect)
                .min_by_key(|a| (!a.starved(now), a.delivery(now), a.last_granted))
            else {
                break;
            };
            self.granted += 1;
            actor.last_granted = self.granted;
            if actor.unanswered() == 0 {
                actor.waiting_since = Some(now);
            }
            actor.until += 1;
            actor.granted_at.push_back(version);
            room -= actor.steps as i64;
            self.changed = true;
        }
        self.changed
    }

    /// The grants to announce; clears the changed flag.
    pub fn grants(&mut self) -> Vec<Grant> {
        self.changed = false;
        self.actors
            .iter()
            .map(|(&actor_id, a)| Grant {
                actor_id,
                heard: a.heard,
                until: a.until,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn until(g: &mut Granter, id: u32) -> u64 {
        g.grants()
            .iter()
            .find(|x| x.actor_id == id)
            .map_or(0, |x| x.until - x.heard)
    }

    /// Actor `id`'s oldest granted chunk (of 100 steps) arrives at `now`.
    fn answer_oldest(g: &mut Granter, id: u32, now: Instant) {
        let oldest = g.grants().iter().find(|x| x.actor_id == id).unwrap().heard;
        g.heard(id, oldest, 100, now);
    }

    #[test]
    fn the_window_is_shared_and_a_dropped_chunk_frees_its_room() {
        let t = Instant::now();
        let mut g = Granter::new(false);
        g.set_window(100, 1);
        // Nobody is known: no grants; each actor's first chunk makes it known.
        assert!(!g.grant(0, 0, t));
        assert!(g.grants().is_empty());
        g.heard(0, 0, 100, t);
        g.heard(1, 0, 100, t);
        // Both chunks are held (200 steps): the window is full.
        assert!(g.grant(200, 0, t));
        assert_eq!((until(&mut g, 0), until(&mut g, 1)), (0, 0));
        // One batch trained: room for one chunk, to the actor granted least recently.
        g.grant(100, 0, t);
        let first = g
            .grants()
            .iter()
            .find(|x| x.until > x.heard)
            .unwrap()
            .actor_id;
        // The other batch trained too: the other actor gets the next chunk.
        g.grant(0, 0, t);
        assert_eq!((until(&mut g, 0), until(&mut g, 1)), (1, 1));
        // actor `first`'s chunk arrives and is dropped as stale (held stays 0): its room is
        // granted again at once, not lost for the rest of the run.
        g.heard(first, 1, 100, t);
        g.grant(0, 0, t);
        assert_eq!(until(&mut g, first), 1);
        assert_eq!(until(&mut g, 1 - first), 1);
    }

    #[test]
    fn an_unanswered_grant_is_revoked_and_the_actor_waits_to_be_heard() {
        let t = Instant::now();
        let mut g = Granter::new(false);
        g.set_window(100, 1);
        g.heard(3, 0, 100, t);
        g.heard(4, 0, 100, t);
        g.grant(0, 0, t);
        assert_eq!((until(&mut g, 3), until(&mut g, 4)), (1, 1));
        // Actor 4 answers, twice; actor 3 does not (dead, or its chunk was lost).
        let later = t + Duration::from_millis(200);
        g.heard(4, 1, 100, later);
        g.grant(0, 0, later);
        assert_eq!((until(&mut g, 3), until(&mut g, 4)), (1, 1));
        let much_later = t + Duration::from_millis(1100);
        g.heard(4, 2, 100, much_later);
        assert!(g.grant(0, 0, much_later));
        assert_eq!((until(&mut g, 3), until(&mut g, 4)), (0, 2));
        // Heard again (restarted: its sequences start over), it is granted again.
        g.heard(3, 0, 100, much_later);
        g.grant(0, 0, much_later);
        let listed = g.grants();
        let three = listed.iter().find(|x| x.actor_id == 3).unwrap();
        assert_eq!((three.heard, three.until), (1, 1));
        // In process nothing is revoked however long an actor takes.
        let mut g = Granter::new(true);
        g.set_window(100, 0);
        g.heard(0, 0, 100, t);
        g.grant(0, 0, t);
        g.grants();
        assert!(!g.grant(0, 0, t + Duration::from_secs(60)));
        assert_eq!(until(&mut g, 0), 1);
    }

    #[test]
    fn actors_gone_for_long_are_forgotten_and_the_list_is_bounded() {
        let t = Instant::now();
        let mut g = Granter::new(false);
        g.set_window(100, 1);
        g.heard(1, 0, 100, t);
        g.heard(2, 0, 100, t + FORGET_AFTER / 2);
        assert!(g.grant(0, 0, t + FORGET_AFTER + Duration::from_secs(1)));
        let ids: Vec<u32> = g.grants().iter().map(|x| x.actor_id).collect();
        assert_eq!(ids, [2]);
        for id in 0..MAX_GRANTS as u32 + 10 {
            g.heard(id + 10, 0, 100, t + FORGET_AFTER);
        }
        assert_eq!(g.grants().len(), MAX_GRANTS);
    }

    #[test]
    fn a_newcomer_and_an_actor_once_slow_are_not_starved() {
        let ms = Duration::from_millis;
        let t = Instant::now();
        let mut g = Granter::new(false);
        g.set_window(100, 1);
        g.heard(0, 0, 100, t);
        // Actor 0 answers every grant in 10 ms, for 200 ms.
        let mut now = t;
        for _ in 0..20 {
            g.grant(0, 0, now);
            now += ms(10);
            answer_oldest(&mut g, 0, now);
        }
        // Actor 1 joins: taken to be as fast as actor 0 (not as slow as the run is old), it
        // is granted the room actor 0 would have had second.
        g.heard(1, 0, 100, now);
        g.grant(0, 0, now);
        assert_eq!((until(&mut g, 0), until(&mut g, 1)), (1, 1));
        // Actor 0 goes on answering every 10 ms; actor 1's chunk takes 0.9 s (within its
        // patience, so it is not revoked): its estimate grows to about 0.23 s.
        let tick = |g: &mut Granter, now: Instant| {
            if until(g, 0) > 0 {
                answer_oldest(g, 0, now);
            }
            g.grant(0, 0, now);
        };
        for _ in 0..90 {
            now += ms(10);
            tick(&mut g, now);
        }
        answer_oldest(&mut g, 1, now);
        // Actor 0 answers sooner: it is granted all the room...
        for _ in 0..50 {
            now += ms(10);
            tick(&mut g, now);
            assert_eq!((until(&mut g, 0), until(&mut g, 1)), (2, 0));
        }
        // ...until actor 1 has gone a second without a grant: then it goes first, and its
        // next chunk is measured.
        for _ in 0..51 {
            now += ms(10);
            tick(&mut g, now);
        }
        assert_eq!(until(&mut g, 1), 1);
    }

    #[test]
    fn a_surplus_fills_the_window_and_nothing_more_is_granted() {
        let t = Instant::now();
        let mut g = Granter::new(false);
        g.set_window(100, 1);
        g.heard(0, 0, 100, t);
        g.grant(300, 0, t);
        assert_eq!(until(&mut g, 0), 0);
        g.grant(150, 0, t);
        assert_eq!(until(&mut g, 0), 1, "50 steps of room: one more chunk");
    }
}
