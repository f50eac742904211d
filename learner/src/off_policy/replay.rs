//! The replay memory: transitions with their 1-step and n-step targets' ingredients, the
//! demonstration's held for good in front of the agent's own ring, drawn in proportion to
//! their priorities (a sum tree) with importance weights.
//!
//! Memory: each transition keeps three observations (s, s_{t+1}, s_{t+n}), its action and
//! five scalars: `(3 obs_dim + action_dim + 5) x 4` bytes, plus 16 bytes of sum tree per
//! leaf (a power of two at least the capacity) — 0.5 GB for a million Humanoid transitions,
//! 50 MB for a million of CartPole's.

use rand::Rng;

use crate::Error;

/// Transitions, column by column; row i of each column is transition i.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    /// s_{t+1} (anything when `terminal`: it is never read).
    pub next_obs: Vec<f32>,
    /// The step ended the episode by termination: no bootstrap from s_{t+1}.
    pub terminal: Vec<bool>,
    /// sum_{i < m} gamma^i r_{t+i} over the `n_steps` = m steps the window reached.
    pub n_returns: Vec<f32>,
    /// s_{t+m}.
    pub n_obs: Vec<f32>,
    pub n_steps: Vec<u32>,
    /// The window ended in a termination.
    pub n_terminal: Vec<bool>,
}

/// One transition's fields, as [`Transitions::push`] takes them.
pub struct TransitionRef<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: f32,
    pub next_obs: &'a [f32],
    pub terminal: bool,
    pub n_return: f32,
    pub n_obs: &'a [f32],
    pub n_steps: u32,
    pub n_terminal: bool,
}

impl Transitions {
    pub fn new(obs_dim: usize, action_dim: usize) -> Transitions {
        Transitions {
            obs_dim,
            action_dim,
            ..Transitions::default()
        }
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn push(&mut self, t: TransitionRef) {
        self.obs.extend_from_slice(t.obs);
        self.actions.extend_from_slice(t.action);
        self.rewards.push(t.reward);
        self.next_obs.extend_from_slice(t.next_obs);
        self.terminal.push(t.terminal);
        self.n_returns.push(t.n_return);
        self.n_obs.extend_from_slice(t.n_obs);
        self.n_steps.push(t.n_steps);
        self.n_terminal.push(t.n_terminal);
    }

    /// Overwrites row `i` with `src`'s row `j`.
    fn set(&mut self, i: usize, src: &Transitions, j: usize) {
        let (d, a) = (self.obs_dim, self.action_dim);
        let row = |v: &[f32], w: usize, k: usize| v[k * w..(k + 1) * w].to_vec();
        self.obs[i * d..(i + 1) * d].copy_from_slice(&row(&src.obs, d, j));
        self.actions[i * a..(i + 1) * a].copy_from_slice(&row(&src.actions, a, j));
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(&row(&src.next_obs, d, j));
        self.n_obs[i * d..(i + 1) * d].copy_from_slice(&row(&src.n_obs, d, j));
        self.rewards[i] = src.rewards[j];
        self.terminal[i] = src.terminal[j];
        self.n_returns[i] = src.n_returns[j];
        self.n_steps[i] = src.n_steps[j];
        self.n_terminal[i] = src.n_terminal[j];
    }

    /// Appends `src`'s row `j`.
    fn push_row(&mut self, src: &Transitions, j: usize) {
        let (d, a) = (src.obs_dim, src.action_dim);
        self.push(TransitionRef {
            obs: &src.obs[j * d..(j + 1) * d],
            action: &src.actions[j * a..(j + 1) * a],
            reward: src.rewards[j],
            next_obs: &src.next_obs[j * d..(j + 1) * d],
            terminal: src.terminal[j],
            n_return: src.n_returns[j],
            n_obs: &src.n_obs[j * d..(j + 1) * d],
            n_steps: src.n_steps[j],
            n_terminal: src.n_terminal[j],
        });
    }

    /// Rows `indices` of this memory, in that order.
    pub fn rows(&self, indices: &[usize]) -> Transitions {
        let mut out = Transitions::new(self.obs_dim, self.action_dim);
        for &i in indices {
            out.push_row(self, i);
        }
        out
    }
}

/// A binary tree of sums over `leaves` priorities: O(log n) updates and proportional draws.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SumTree {
    /// Leaves start at `size`; node k sums nodes 2k and 2k + 1.
    nodes: Vec<f64>,
    size: usize,
}

impl SumTree {
    fn new(leaves: usize) -> SumTree {
        let size = leaves.next_power_of_two().max(1);
        SumTree {
            nodes: vec![0.0; 2 * size],
            size,
        }
    }

    fn total(&self) -> f64 {
        self.nodes[1]
    }

    pub(super) fn get(&self, leaf: usize) -> f64 {
        self.nodes[self.size + leaf]
    }

    pub(super) fn set(&mut self, leaf: usize, value: f64) {
        let mut k = self.size + leaf;
        self.nodes[k] = value;
        while k > 1 {
            k /= 2;
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
        }
    }

    /// The leaf where the running sum passes `mass` (in [0, total)).
    fn find(&self, mut mass: f64) -> usize {
        let mut k = 1;
        while k < self.size {
            let left = self.nodes[2 * k];
            if mass < left || self.nodes[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                mass -= left;
                k = 2 * k + 1;
            }
        }
        k - self.size
    }
}

/// A draw from the memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Rows of the memory (demonstration rows first: `row < demo_len`).
    pub rows: Vec<usize>,
    pub transitions: Transitions,
    /// Importance weights, the largest of the draw 1.
    pub weights: Vec<f32>,
    /// Which rows are the demonstration's.
    pub is_demo: Vec<bool>,
}

/// The prioritised memory: rows `0..demo_len` the demonstration's, for good; the rest the
/// agent's, overwritten oldest first once `capacity` is reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    pub memory: Transitions,
    pub(super) demo_len: usize,
    pub(super) capacity: usize,
    /// The next own row to overwrite once full (an index past the demonstration's).
    pub(super) next: usize,
    pub(super) tree: SumTree,
    /// Priorities are `(|delta| + epsilon + bonus)^alpha`.
    alpha: f64,
    epsilon: f64,
    demo_bonus: f64,
    /// The largest priority given so far: what a new transition starts with.
    pub(super) max_priority: f64,
}

impl Replay {
    /// A memory of `capacity` holding `demo` for good; refused when the demonstration
    /// leaves no room for the agent's own transitions.
    pub fn new(
        demo: Transitions,
        capacity: usize,
        alpha: f64,
        epsilon: f64,
        demo_bonus: f64,
    ) -> Result<Replay, Error> {
        if demo.len() >= capacity {
            return Err(Error::Config(format!(
                "replay.capacity ({capacity}) must exceed the demonstration's {} transitions",
                demo.len()
            )));
        }
        let mut replay = Replay {
            demo_len: demo.len(),
            memory: demo,
            capacity,
            next: 0,
            tree: SumTree::new(capacity),
            alpha,
            epsilon,
            demo_bonus,
            max_priority: 1.0,
        };
        replay.next = replay.demo_len;
        for row in 0..replay.demo_len {
            let p = replay.priority(row, replay.max_priority);
            replay.tree.set(row, p);
        }
        Ok(replay)
    }

    pub fn len(&self) -> usize {
        self.memory.len()
    }

    pub fn is_empty(&self) -> bool {
        self.memory.is_empty()
    }

    pub fn demo_len(&self) -> usize {
        self.demo_len
    }

    fn priority(&self, row: usize, error: f64) -> f64 {
        let bonus = if row < self.demo_len {
            self.demo_bonus
        } else {
            0.0
        };
        (error + self.epsilon + bonus).powf(self.alpha)
    }

    /// Adds the agent's transitions, each at the largest priority so far.
    pub fn extend(&mut self, new: &Transitions) {
        for j in 0..new.len() {
            let row = if self.memory.len() < self.capacity {
                self.memory.push_row(new, j);
                self.memory.len() - 1
            } else {
                let row = self.next;
                self.memory.set(row, new, j);
                self.next = if row + 1 == self.capacity {
                    self.demo_len
                } else {
                    row + 1
                };
                row
            };
            let p = self.priority(row, self.max_priority);
            self.tree.set(row, p);
        }
    }

    /// `count` transitions drawn in proportion to their priorities (one from each of
    /// `count` equal strata of the total), with importance weights for `beta`.
    pub fn sample(&self, count: usize, beta: f64, rng: &mut impl Rng) -> Sample {
        let total = self.tree.total();
        let n = self.len() as f64;
        let stratum = total / count as f64;
        let rows: Vec<usize> = (0..count)
            .map(|k| {
                let mass = stratum * (k as f64 + rng.random::<f64>());
                self.tree
                    .find(mass.min(total * (1.0 - 1e-12)))
                    .min(self.len() - 1)
            })
            .collect();
        let raw: Vec<f64> = rows
            .iter()
            .map(|&r| (n * self.tree.get(r) / total).powf(-beta))
            .collect();
        let top = raw.iter().fold(0.0f64, |m, &w| m.max(w));
        let weights = raw.iter().map(|w| (w / top) as f32).collect();
        self.draw(rows, weights)
    }

    /// `count` transitions drawn uniformly, all weighted 1: `demo_share` of them (rounded)
    /// from the demonstration and the rest from the agent's own (RLPD's symmetric
    /// sampling), or, with a share of 0, from the whole memory alike (SAC's).
    pub fn sample_uniform(&self, count: usize, demo_share: f64, rng: &mut impl Rng) -> Sample {
        let (demo, own) = (self.demo_len, self.len() - self.demo_len);
        let split = demo_share > 0.0 && demo > 0 && own > 0;
        let from_demo = if split {
            (count as f64 * demo_share).round() as usize
        } else {
            0
        };
        let rows = (0..count)
            .map(|k| match (split, k < from_demo) {
                (true, true) => rng.random_range(0..demo),
                (true, false) => demo + rng.random_range(0..own),
                (false, _) => rng.random_range(0..self.len()),
            })
            .collect();
        self.draw(rows, vec![1.0; count])
    }

    fn draw(&self, rows: Vec<usize>, weights: Vec<f32>) -> Sample {
        Sample {
            transitions: self.memory.rows(&rows),
            weights,
            is_demo: rows.iter().map(|&r| r < self.demo_len).collect(),
            rows,
        }
    }

    /// New priorities from the TD errors of the rows just trained on.
    pub fn update_priorities(&mut self, rows: &[usize], errors: &[f32]) {
        for (&row, &e) in rows.iter().zip(errors) {
            let e = f64::from(e.abs());
            self.max_priority = self.max_priority.max(e);
            let p = self.priority(row, e);
            self.tree.set(row, p);
        }
    }

    /// The share of the total priority the demonstration holds (a metric).
    pub fn demo_priority_share(&self) -> f64 {
        let demo: f64 = (0..self.demo_len).map(|r| self.tree.get(r)).sum();
        demo / self.tree.total().max(f64::MIN_POSITIVE)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn transitions(n: usize, first: f32) -> Transitions {
        let mut t = Transitions::new(1, 1);
        for i in 0..n {
            let x = [first + i as f32];
            t.push(TransitionRef {
                obs: &x,
                action: &[0.0],
                reward: x[0],
                next_obs: &x,
                terminal: false,
                n_return: 0.0,
                n_obs: &x,
                n_steps: 1,
                n_terminal: false,
            });
        }
        t
    }

    #[test]
    fn keeps_the_demonstration_and_overwrites_its_own_oldest_first() {
        let mut replay = Replay::new(transitions(3, 100.0), 6, 1.0, 1e-3, 1.0).unwrap();
        replay.extend(&transitions(5, 0.0));
        // 3 demo rows, own 0, 1, 2; then 3 and 4 overwrite 0 and 1.
        assert_eq!(
            replay.memory.rewards,
            vec![100.0, 101.0, 102.0, 3.0, 4.0, 2.0]
        );
        // 10 takes the last row, 11 wraps past the demonstration to the first own one.
        replay.extend(&transitions(2, 10.0));
        assert_eq!(
            replay.memory.rewards,
            vec![100.0, 101.0, 102.0, 11.0, 4.0, 10.0]
        );
        assert_eq!(replay.next, 4);
        let err = Replay::new(transitions(6, 0.0), 6, 1.0, 1e-3, 1.0).unwrap_err();
        assert!(
            err.to_string()
                .contains("must exceed the demonstration's 6"),
            "{err}"
        );
    }

    #[test]
    fn draws_in_proportion_to_priority_with_importance_weights() {
        let mut replay = Replay::new(Transitions::new(1, 1), 4, 1.0, 1e-9, 0.0).unwrap();
        replay.extend(&transitions(4, 0.0));
        replay.update_priorities(&[0, 1, 2, 3], &[1.0, 1.0, 2.0, 4.0]);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut counts = [0usize; 4];
        for _ in 0..2000 {
            let s = replay.sample(8, 1.0, &mut rng);
            for (&r, &w) in s.rows.iter().zip(&s.weights) {
                counts[r] += 1;
                // w is proportional to 1 / priority, the rarest drawn row's 1.
                assert!(w > 0.0 && w <= 1.0);
            }
            assert_eq!(s.transitions.len(), 8);
        }
        let share = |i: usize| counts[i] as f64 / 16000.0;
        for (i, p) in [0.125, 0.125, 0.25, 0.5].iter().enumerate() {
            assert!((share(i) - p).abs() < 0.02, "row {i}: {}", share(i));
        }
        let s = replay.sample(4, 1.0, &mut rng);
        for (&r, &w) in s.rows.iter().zip(&s.weights) {
            let expected = [1.0, 1.0, 0.5, 0.25][r]
                / s.rows
                    .iter()
                    .map(|&q| [1.0, 1.0, 0.5, 0.25][q])
                    .fold(0.0f32, f32::max);
            assert!((w - expected).abs() < 1e-5, "row {r}: {w} vs {expected}");
        }
    }

    #[test]
    fn the_demonstration_s_bonus_raises_its_share() {
        let mut replay = Replay::new(transitions(2, 0.0), 4, 1.0, 1e-3, 1.0).unwrap();
        replay.extend(&transitions(2, 5.0));
        replay.update_priorities(&[0, 1, 2, 3], &[0.5; 4]);
        // (0.5 + 1 + 0.001) per demo row against 0.501 per own row.
        assert!((replay.demo_priority_share() - 1.501 / 2.002).abs() < 1e-9);
    }
}
