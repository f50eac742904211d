//! The learner's threads (`learner_threads` in a config): a minibatch's gradient (the policy's,
//! the critic's, D's) computed over shards of its rows at once, one shard per thread, and
//! summed in shard order, so a seeded run gives the same floats every time for a given thread count (not
//! across counts: a sum in another order rounds differently). One thread runs everything on
//! the caller's thread, as before there were threads.

use std::sync::Arc;

use rayon::prelude::*;

use crate::Error;

/// The most threads a learner takes: past this the shards of a 64-row minibatch are a few
/// rows each and cost more to hand out than to compute.
pub const MAX_THREADS: usize = 64;

/// The learner's threads: a pool of `count` (none for one), kept for the learner's life so
/// that handing out a shard costs a wake-up, not a thread start.
#[derive(Clone)]
pub struct Threads {
    count: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl std::fmt::Debug for Threads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Threads({})", self.count)
    }
}

impl Default for Threads {
    /// One thread: everything on the caller's.
    fn default() -> Self {
        Threads {
            count: 1,
            pool: None,
        }
    }
}

impl Threads {
    /// `count` threads (1 ..= [`MAX_THREADS`], checked with the config).
    pub fn new(count: usize) -> Result<Threads, Error> {
        let pool = match count {
            1 => None,
            _ => Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(count)
                    .thread_name(|i| format!("pofd-learner-{i}"))
                    // As the learner's own thread does while it updates: subnormal gradients
                    // and moments cost a hundred times a normal number's arithmetic.
                    .start_handler(|_| crate::subnormal::flush_for_this_threads_life())
                    .build()
                    .map_err(|e| Error::Config(format!("threads = {count}: {e}")))?,
            )),
        };
        Ok(Threads { count, pool })
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// `f` on one of the pool's threads, so that the shards it hands out start on threads
    /// that are awake (the caller's own thread when there is no pool).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }

    /// `f(i, &mut items[i])` for every item, at once over the threads; returns when all are
    /// done.
    pub fn each<T: Send>(&self, items: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
        match &self.pool {
            Some(pool) => pool.install(|| {
                items
                    .par_iter_mut()
                    .enumerate()
                    .with_max_len(1)
                    .for_each(|(i, item)| f(i, item))
            }),
            None => items
                .iter_mut()
                .enumerate()
                .for_each(|(i, item)| f(i, item)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_is_visited_once_on_the_pool() {
        for count in [1, 2, 3] {
            let threads = Threads::new(count).unwrap();
            let mut items = vec![0usize; 7];
            threads.each(&mut items, |i, x| *x += i + 1);
            assert_eq!(items, (1..=7).collect::<Vec<_>>());
            let on_pool = threads.install(|| rayon::current_thread_index().is_some());
            assert_eq!(on_pool, count > 1, "{count} threads");
        }
    }

    /// The pool's threads flush subnormals to zero, as the learner's thread does while it
    /// updates (inside its guard, which a job handed to the pool does not carry).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_pools_threads_flush_subnormals() {
        let product = |a: f32, b: f32| std::hint::black_box(a) * std::hint::black_box(b);
        let (a, b) = (2f32.powi(-70), 2f32.powi(-60));
        let threads = Threads::new(2).unwrap();
        let mut items = vec![1f32; 4];
        threads.each(&mut items, |_, x| *x = product(a, b));
        assert_eq!(items, vec![0.0; 4], "a subnormal result on a pool thread");
        let _flush = crate::subnormal::FlushSubnormals::new();
        for count in [1, 2] {
            let threads = Threads::new(count).unwrap();
            let flushed = threads.install(|| product(a, b));
            assert_eq!(flushed, 0.0, "{count} threads");
        }
    }
}
