//! Generalised advantage estimation over one chunk (step-major, `t * E + e`).
//!
//! A terminated step has no future: its target is the reward alone. A truncated step's
//! episode was cut by the time limit, so it bootstraps from V(final observation) but does not
//! continue into the next episode. The chunk's tail bootstraps from V(obs after the last step).

/// Advantages and returns (advantage + value) for `rewards` of a chunk.
#[allow(clippy::too_many_arguments)] // the columns of a chunk, named as in the paper
pub fn gae(
    num_envs: usize,
    rewards: &[f64],
    values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    bootstrap_values: &[f32],
    last_values: &[f32],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let steps = n / num_envs;
    let mut advantages = vec![0.0; n];
    for (e, &last) in last_values.iter().enumerate().take(num_envs) {
        let mut running = 0.0;
        for t in (0..steps).rev() {
            let i = t * num_envs + e;
            let v = f64::from(values[i]);
            running = if terminated[i] {
                rewards[i] - v
            } else if truncated[i] {
                rewards[i] + gamma * f64::from(bootstrap_values[i]) - v
            } else {
                let next = if t + 1 == steps {
                    f64::from(last)
                } else {
                    f64::from(values[i + num_envs])
                };
                rewards[i] + gamma * next - v + gamma * lambda * running
            };
            advantages[i] = running;
        }
    }
    let returns = advantages
        .iter()
        .zip(values)
        .map(|(a, v)| a + f64::from(*v))
        .collect();
    (advantages, returns)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn hand_computed_termination_and_truncation() {
        // One env, 4 steps: rewards 1, values 0.5; step 1 terminates, step 3 is cut by the
        // time limit with V(final obs) = 2.0; the chunk then ends (last value unused).
        let (g, l) = (0.9, 0.8);
        let rewards = [1.0; 4];
        let values = [0.5f32; 4];
        let terminated = [false, true, false, false];
        let truncated = [false, false, false, true];
        let bootstrap = [0.0, 0.0, 0.0, 2.0];
        let (adv, ret) = gae(
            1,
            &rewards,
            &values,
            &terminated,
            &truncated,
            &bootstrap,
            &[9.0],
            g,
            l,
        );
        // t=3: 1 + 0.9*2 - 0.5 = 2.3 (no continuation into the next episode)
        // t=2: delta = 1 + 0.9*0.5 - 0.5 = 0.95; adv = 0.95 + 0.72*2.3 = 2.606
        // t=1: terminal: 1 - 0.5 = 0.5
        // t=0: delta = 1 + 0.45 - 0.5 = 0.95; adv = 0.95 + 0.72*0.5 = 1.31
        close(&adv, &[1.31, 0.5, 2.606, 2.3]);
        close(&ret, &[1.81, 1.0, 3.106, 2.8]);
        // Had step 3 terminated instead, the bootstrap value would not count.
        let (adv, _) = gae(
            1,
            &rewards,
            &values,
            &[false, true, false, true],
            &[false; 4],
            &bootstrap,
            &[9.0],
            g,
            l,
        );
        assert!((adv[3] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_tail_bootstraps_per_env_from_the_last_values() {
        // Two envs interleaved, 2 steps, no episode ends.
        let rewards = [0.0, 1.0, 0.0, 1.0];
        let values = [0.0f32; 4];
        let (adv, _) = gae(
            2,
            &rewards,
            &values,
            &[false; 4],
            &[false; 4],
            &[0.0; 4],
            &[10.0, 0.0],
            0.5,
            1.0,
        );
        // env 0: t=1: 0 + 0.5*10 = 5; t=0: 0 + 0 + 0.5*5 = 2.5
        // env 1: t=1: 1; t=0: 1 + 0.5*1 = 1.5
        close(&adv, &[2.5, 1.5, 5.0, 1.0]);
    }
}
