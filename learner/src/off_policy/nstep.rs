//! Transitions from what actors stream and from the demonstration, with n-step returns.
//!
//! Each env of each actor is a stream of steps. A step's transition is complete once the
//! observation n steps later has arrived, or once its episode has ended: a termination ends
//! the window without a bootstrap, a time-limit truncation bootstraps from the final
//! observation (as GAE treats them). Steps still waiting at a chunk's end wait for the
//! actor's next chunk; a gap in an actor's sequence drops them.

use std::collections::{HashMap, VecDeque};

use pofd_core::chunk::Chunk;
use pofd_core::demo::Demonstration;

use super::replay::{TransitionRef, Transitions};

struct Step {
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: f32,
}

/// Steps whose windows are not complete yet.
#[derive(Default)]
struct Window {
    steps: VecDeque<Step>,
}

/// How far the windows reach and how they discount.
#[derive(Debug, Clone, Copy)]
pub struct NStep {
    pub n: usize,
    pub gamma: f64,
}

impl NStep {
    /// The front step's transition: `after` is the observation after the window's last
    /// step, `terminal` whether that step terminated.
    fn emit(&self, w: &mut Window, after: &[f32], terminal: bool, out: &mut Transitions) {
        let Some(front) = w.steps.front() else {
            return;
        };
        let (mut n_return, mut discount) = (0.0f64, 1.0f64);
        for s in &w.steps {
            n_return += discount * f64::from(s.reward);
            discount *= self.gamma;
        }
        let single = w.steps.len() == 1;
        let next_obs = if single { after } else { &w.steps[1].obs };
        out.push(TransitionRef {
            obs: &front.obs,
            action: &front.action,
            reward: front.reward,
            next_obs,
            terminal: terminal && single,
            n_return: n_return as f32,
            n_obs: after,
            n_steps: w.steps.len() as u32,
            n_terminal: terminal,
        });
        w.steps.pop_front();
    }

    /// Takes one step of a stream; completes what it completes into `out`. `end`: the
    /// episode ended at this step, with its final observation and whether it terminated.
    fn step(&self, w: &mut Window, step: Step, end: Option<(&[f32], bool)>, out: &mut Transitions) {
        if w.steps.len() == self.n {
            let obs = step.obs.clone();
            self.emit(w, &obs, false, out);
        }
        w.steps.push_back(step);
        if let Some((last, terminated)) = end {
            while !w.steps.is_empty() {
                self.emit(w, last, terminated, out);
            }
        }
    }

    /// The demonstration's transitions. An episode shorter than the env's limit terminated;
    /// one that reached it was truncated, and its last step, whose next observation the
    /// file does not hold, gives no transition of its own (the windows before it bootstrap
    /// from its observation).
    pub fn demo(
        &self,
        demo: &Demonstration,
        rewards: &[f32],
        max_episode_steps: usize,
    ) -> Transitions {
        let (d, a) = (demo.obs_dim, demo.action_dim);
        let mut out = Transitions::new(d, a);
        let mut at = 0;
        for &len in &demo.episode_lengths {
            let mut w = Window::default();
            let terminated = len < max_episode_steps;
            for (t, &reward) in rewards.iter().enumerate().skip(at).take(len) {
                let obs = &demo.obs[t * d..(t + 1) * d];
                let last = t + 1 == at + len;
                if last && !terminated {
                    while !w.steps.is_empty() {
                        self.emit(&mut w, obs, false, &mut out);
                    }
                    break;
                }
                let step = Step {
                    obs: obs.to_vec(),
                    action: demo.actions[t * a..(t + 1) * a].to_vec(),
                    reward,
                };
                // The observation after a termination is never read.
                let end = last.then_some((obs, true));
                self.step(&mut w, step, end, &mut out);
            }
            at += len;
        }
        out
    }
}

/// The windows of every actor's envs.
#[derive(Default)]
pub struct Streams {
    /// (actor, env) -> its window; the actor's next expected chunk sequence.
    windows: HashMap<(u32, usize), Window>,
    next_sequence: HashMap<u32, u64>,
}

impl Streams {
    /// The transitions `chunk` completes, its steps paid `rewards` (step-major, as the
    /// chunk's columns).
    pub fn extend(&mut self, nstep: NStep, chunk: &Chunk, rewards: &[f32], out: &mut Transitions) {
        let (d, a, e) = (chunk.obs_dim, chunk.action_dim, chunk.num_envs);
        let expected = self
            .next_sequence
            .insert(chunk.actor_id, chunk.sequence + 1);
        if expected != Some(chunk.sequence) {
            // A new actor, or chunks lost between: what waited cannot be completed.
            self.windows
                .retain(|(actor, _), _| *actor != chunk.actor_id);
        }
        let mut ended = 0;
        for (i, &reward) in rewards.iter().enumerate().take(chunk.len()) {
            let w = self.windows.entry((chunk.actor_id, i % e)).or_default();
            let end = (chunk.terminated[i] || chunk.truncated[i]).then(|| {
                let last = &chunk.final_obs[ended * d..(ended + 1) * d];
                ended += 1;
                (last, chunk.terminated[i])
            });
            let step = Step {
                obs: chunk.obs[i * d..(i + 1) * d].to_vec(),
                action: chunk.actions[i * a..(i + 1) * a].to_vec(),
                reward,
            };
            nstep.step(w, step, end, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-env stream whose observation is the step index and whose reward is 1 per step.
    fn chunk(sequence: u64, first: usize, steps: usize, ends: &[(usize, bool)]) -> Chunk {
        let mut c = Chunk {
            actor_id: 0,
            sequence,
            policy_version: 0,
            steps,
            num_envs: 1,
            obs_dim: 1,
            action_dim: 1,
            obs: (first..first + steps).map(|t| t as f32).collect(),
            actions: vec![0.0; steps],
            log_probs: vec![0.0; steps],
            values: vec![0.0; steps],
            dense_rewards: vec![1.0; steps],
            sparse_rewards: None,
            reward_state_dim: 0,
            reward_states: Vec::new(),
            terminated: vec![false; steps],
            truncated: vec![false; steps],
            bootstrap_values: vec![0.0; steps],
            final_obs: Vec::new(),
            last_values: vec![0.0],
            obs_moments: pofd_core::normalizer::RunningMoments::new(1),
            episodes: Vec::new(),
        };
        for &(t, terminated) in ends {
            c.terminated[t - first] = terminated;
            c.truncated[t - first] = !terminated;
            c.final_obs.push(-(t as f32));
        }
        c
    }

    #[test]
    fn windows_span_chunks_and_stop_at_episode_ends() {
        let nstep = NStep { n: 3, gamma: 0.5 };
        let mut streams = Streams::default();
        let mut out = Transitions::new(1, 1);
        // Steps 0-3, then 4-7 with a truncation at 5 (final obs -5) and a termination at 7.
        streams.extend(nstep, &chunk(0, 0, 4, &[]), &[1.0; 4], &mut out);
        assert_eq!(out.obs, vec![0.0], "step 0's window closes at step 3");
        streams.extend(
            nstep,
            &chunk(1, 4, 4, &[(5, false), (7, true)]),
            &[1.0; 4],
            &mut out,
        );
        assert_eq!(out.obs, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert_eq!(out.n_obs, vec![3.0, 4.0, 5.0, -5.0, -5.0, -5.0, -7.0, -7.0]);
        assert_eq!(out.n_steps, vec![3, 3, 3, 3, 2, 1, 2, 1]);
        assert_eq!(
            out.n_returns,
            vec![1.75, 1.75, 1.75, 1.75, 1.5, 1.0, 1.5, 1.0]
        );
        assert_eq!(out.next_obs, vec![1.0, 2.0, 3.0, 4.0, 5.0, -5.0, 7.0, -7.0]);
        // Truncation bootstraps; only the terminated step and its window do not.
        assert_eq!(
            out.terminal,
            vec![false, false, false, false, false, false, false, true]
        );
        assert_eq!(
            out.n_terminal,
            vec![false, false, false, false, false, false, true, true]
        );
        // A gap in the sequence drops what waited.
        let mut out = Transitions::new(1, 1);
        streams.extend(nstep, &chunk(2, 8, 2, &[]), &[1.0; 2], &mut out);
        streams.extend(nstep, &chunk(5, 20, 2, &[]), &[1.0; 2], &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn a_truncated_demonstration_episode_bootstraps_from_its_last_observation() {
        let demo = Demonstration {
            env_id: "CartPole-v1".into(),
            source: "test".into(),
            obs_dim: 1,
            action_dim: 1,
            discrete: true,
            obs: (0..5).map(|t| t as f32).collect(),
            actions: vec![1.0; 5],
            rewards: None,
            episode_lengths: vec![3, 2],
            episode_returns: None,
            sparse_returns: None,
        };
        let nstep = NStep { n: 2, gamma: 1.0 };
        // With a limit of 3 the first episode was truncated, the second terminated.
        let t = nstep.demo(&demo, &[1.0; 5], 3);
        assert_eq!(t.obs, vec![0.0, 1.0, 3.0, 4.0]);
        assert_eq!(t.n_obs, vec![2.0, 2.0, 4.0, 4.0]);
        assert_eq!(t.n_steps, vec![2, 1, 2, 1]);
        assert_eq!(t.n_terminal, vec![false, false, true, true]);
        assert_eq!(t.terminal, vec![false, false, false, true]);
    }
}
