//! Vectorised stepping with auto-reset, on real envs.

use pofd_actor::{SparseSpec, VecEnv, envs};
use pofd_core::Env;
use rand::{Rng, SeedableRng};

#[test]
fn auto_resets_and_keeps_the_final_observation() {
    let n = 3;
    let mut venv = VecEnv::new("CartPole-v1", None, n).unwrap();
    venv.reset(10).unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let mut lengths = vec![0usize; n];
    let mut finished = 0;
    for _ in 0..400 {
        let actions: Vec<f64> = (0..n)
            .map(|_| f64::from(rng.random_range(0..2u8)))
            .collect();
        venv.step(&actions).unwrap();
        for (i, length) in lengths.iter_mut().enumerate() {
            *length += 1;
            let done = venv.terminated()[i] || venv.truncated()[i];
            assert_eq!(venv.final_obs(i).is_some(), done);
            if let Some(last) = venv.final_obs(i) {
                // The episode ended out of bounds; the new one starts near the origin.
                assert!(last[0].abs() > 2.4 || last[2].abs() > 0.2094, "{last:?}");
                let row = &venv.obs()[4 * i..4 * i + 4];
                assert!(row.iter().all(|x| x.abs() <= 0.05), "{row:?}");
            }
        }
        for ep in venv.take_finished() {
            finished += 1;
            assert_eq!(ep.length, lengths[ep.env_index]);
            assert_eq!(
                ep.dense_return, ep.length as f64,
                "CartPole pays 1 per step"
            );
            assert!(ep.terminated && ep.sparse_return.is_none());
            lengths[ep.env_index] = 0;
        }
    }
    assert!(finished > 10, "random CartPole episodes last ~20 steps");
}

#[test]
fn matches_single_envs_stepped_by_hand() {
    let n = 2;
    let spec = SparseSpec::Progress { unit: 1.0 };
    let mut venv = VecEnv::new("Hopper-v4", Some(&spec), n).unwrap();
    let mut singles: Vec<_> = (0..n)
        .map(|_| pofd_actor::Sparse::new(envs::make("Hopper-v4").unwrap(), spec.clone()).unwrap())
        .collect();
    venv.reset(5).unwrap();
    let mut obs = vec![vec![0.0; 11]; n];
    for (i, env) in singles.iter_mut().enumerate() {
        env.reset(Some(5 + i as u64), &mut obs[i]).unwrap();
        assert_eq!(&venv.obs()[11 * i..11 * (i + 1)], obs[i].as_slice());
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    for _ in 0..300 {
        let actions: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        venv.step(&actions).unwrap();
        for (i, env) in singles.iter_mut().enumerate() {
            let step = env.step(&actions[3 * i..3 * i + 3], &mut obs[i]).unwrap();
            assert_eq!(venv.rewards()[i], step.reward);
            assert_eq!(
                venv.sparse_rewards().unwrap()[i],
                step.sparse_reward.unwrap()
            );
            if step.terminated || step.truncated {
                assert_eq!(venv.final_obs(i).unwrap(), obs[i].as_slice());
                env.reset(None, &mut obs[i]).unwrap();
            }
            assert_eq!(&venv.obs()[11 * i..11 * (i + 1)], obs[i].as_slice());
        }
    }
}

#[test]
fn sparse_returns_are_summed_per_episode() {
    let spec = SparseSpec::Survival {
        steps: 10,
        every: false,
    };
    let mut venv = VecEnv::new("CartPole-v1", Some(&spec), 4).unwrap();
    venv.reset(0).unwrap();
    let mut episodes = Vec::new();
    for t in 0..300 {
        // Alternate pushes: episodes last long enough to pass 10 steps sometimes.
        let a = f64::from(u8::from(t % 2 == 0));
        venv.step(&[a; 4]).unwrap();
        episodes.extend(venv.take_finished());
    }
    assert!(!episodes.is_empty());
    for ep in &episodes {
        let expected = if ep.length >= 10 { 1.0 } else { 0.0 };
        assert_eq!(ep.sparse_return, Some(expected), "{ep:?}");
    }
}

#[test]
fn wrong_action_batches_are_errors() {
    let mut venv = VecEnv::new("Hopper-v4", None, 2).unwrap();
    venv.reset(0).unwrap();
    let err = venv.step(&[0.0; 5]).unwrap_err().to_string();
    assert!(err.contains('6') && err.contains('5'), "{err}");
    assert!(VecEnv::new("Hopper-v4", None, 0).is_err());
    let goal = SparseSpec::Goal;
    assert!(VecEnv::new("Hopper-v4", Some(&goal), 1).is_err());
}
