//! One iteration of D in Algorithm 1: update D on the rollout's pairs against the
//! demonstration's (step 3), then judge every pair of the rollout with the *updated* D
//! (step 4 reads these logits), and, with `absorbing`, the absorbing state too.
//!
//! The absorbing state (Kostrikov et al. 2019, `discriminator.absorbing`): D's input gets one
//! more column, 0 after every observation; each terminated episode adds one row of the
//! absorbing state (zero observation and action, the column 1) to its class, so D learns
//! whether the policy ends episodes more often than the demonstration does.

use rand::Rng;

use crate::train::{DiscriminatorStats, DiscriminatorTrainer, Pairs};

/// D's verdict on one rollout.
#[derive(Debug, Clone)]
pub struct Judgement {
    /// The updated D's logit on every (s_t, a_t) of the rollout, in order.
    pub logits: Vec<f64>,
    /// Its logit on the absorbing state, when D judges it.
    pub absorbing_logit: Option<f64>,
    pub stats: DiscriminatorStats,
}

/// Pairs of one class with the absorbing-state column, and `terminations` absorbing rows.
fn with_absorbing(
    pairs: Pairs,
    obs_dim: usize,
    action_dim: usize,
    terminations: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut marked = Vec::with_capacity(pairs.obs.len() + pairs.obs.len() / obs_dim.max(1));
    for o in pairs.obs.chunks(obs_dim) {
        marked.extend_from_slice(o);
        marked.push(0.0);
    }
    let mut absorbing = vec![0.0; obs_dim + 1];
    absorbing[obs_dim] = 1.0;
    let mut actions = pairs.actions.to_vec();
    for _ in 0..terminations {
        marked.extend_from_slice(&absorbing);
        actions.extend(std::iter::repeat_n(0.0, action_dim));
    }
    (marked, actions)
}

fn pairs((obs, actions): &(Vec<f32>, Vec<f32>)) -> Pairs<'_> {
    Pairs { obs, actions }
}

impl DiscriminatorTrainer {
    /// Updates D on `policy` (whose episodes ended `policy_terminations` times) against
    /// `expert` (`expert_terminations`), then judges `policy` with the updated D.
    pub fn judge(
        &mut self,
        policy: Pairs,
        policy_terminations: usize,
        expert: Pairs,
        expert_terminations: usize,
        rng: &mut impl Rng,
    ) -> Judgement {
        if !self.config.absorbing {
            let (stats, logits) = self.update_and_judge(policy, expert, rng);
            return Judgement {
                logits,
                absorbing_logit: None,
                stats,
            };
        }
        // D's input is the observation and the absorbing column.
        let (obs_dim, action_dim) = (self.obs_dim() - 1, self.action_dim());
        let policy_rows = with_absorbing(policy, obs_dim, action_dim, policy_terminations);
        let expert_rows = with_absorbing(expert, obs_dim, action_dim, expert_terminations);
        let (stats, mut logits) =
            self.update_and_judge(pairs(&policy_rows), pairs(&expert_rows), rng);
        let empty = Pairs {
            obs: &[],
            actions: &[],
        };
        let absorbing = with_absorbing(empty, obs_dim, action_dim, 1);
        logits.truncate(policy.len(obs_dim));
        Judgement {
            logits,
            absorbing_logit: self.logits(pairs(&absorbing)).first().copied(),
            stats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_absorbing_column_follows_every_observation_and_each_ending_adds_a_row() {
        let pairs = Pairs {
            obs: &[1.0, 2.0, 3.0, 4.0],
            actions: &[1.0, 0.5],
        };
        let (obs, actions) = with_absorbing(pairs, 2, 1, 2);
        assert_eq!(
            obs,
            [1.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(actions, [1.0, 0.5, 0.0, 0.0]);
    }

    /// Algorithm 1's order, pinned: step 4 reads D after step 3's update of this iteration,
    /// not the D the rollout was collected under.
    #[test]
    fn the_rollout_is_judged_by_d_after_this_iterations_update() {
        use burn::tensor::Device;
        use pofd_core::policy::ActionKind;
        use rand::SeedableRng;

        use crate::model::DiscriminatorConfig;

        let kind = ActionKind::Gaussian {
            dim: 1,
            low: -1.0,
            high: 1.0,
        };
        let (obs_p, obs_e): (Vec<f32>, Vec<f32>) = (0..200)
            .map(|i| (1.0 + 0.001 * i as f32, -1.0 - 0.001 * i as f32))
            .unzip();
        let actions = vec![0.0_f32; 100];
        let (policy, expert) = (
            Pairs {
                obs: &obs_p,
                actions: &actions,
            },
            Pairs {
                obs: &obs_e,
                actions: &actions,
            },
        );
        for absorbing in [false, true] {
            let config = DiscriminatorConfig {
                steps: 20,
                absorbing,
                ..DiscriminatorConfig::default()
            };
            let width = 2 + usize::from(absorbing);
            let fresh = || DiscriminatorTrainer::new(width, kind, config.clone(), &Device::flex());
            let mut d = fresh();
            let (model, optimizer) = d.to_bytes();
            let mut before = fresh();
            before.restore(&model, &optimizer).unwrap();
            let judgement = d.judge(policy, 1, expert, 1, &mut rand_pcg::Pcg64::seed_from_u64(0));
            let rows = with_absorbing(policy, 2, 1, 0);
            let judged_by = |t: &DiscriminatorTrainer| match absorbing {
                true => t.logits(pairs(&rows)),
                false => t.logits(policy),
            };
            assert_eq!(judgement.logits, judged_by(&d), "absorbing {absorbing}");
            assert_ne!(
                judgement.logits,
                judged_by(&before),
                "absorbing {absorbing}"
            );
        }
    }
}
