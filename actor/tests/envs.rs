//! Behaviour of the environments through the public `Env` interface, on real MuJoCo.

use pofd_actor::{Error, envs};
use pofd_core::{Env, SimState};

fn obs_for(env: &dyn Env) -> Vec<f64> {
    vec![0.0; env.spec().obs_dim]
}

#[test]
fn every_registered_env_builds_resets_and_steps() {
    for spec in &pofd_core::env::ENV_SPECS {
        let mut env = envs::make(spec.id).unwrap();
        let mut obs = obs_for(env.as_ref());
        env.reset(Some(0), &mut obs).unwrap();
        assert!(obs.iter().all(|x| x.is_finite()), "{}", spec.id);
        let action = vec![0.0; spec.action_dim()];
        let step = env.step(&action, &mut obs).unwrap();
        assert!(step.reward.is_finite(), "{}", spec.id);
        assert_eq!(env.elapsed_steps(), 1);
    }
}

#[test]
fn unknown_id_names_the_valid_ones() {
    let err = envs::make("Hoper-v4").err().unwrap().to_string();
    assert!(
        err.contains("Hoper-v4") && err.contains("Hopper-v4") && err.contains("Ant-v4"),
        "{err}"
    );
}

#[test]
fn bad_actions_are_errors_and_leave_the_state_alone() {
    let mut env = envs::make("Hopper-v4").unwrap();
    let mut obs = obs_for(env.as_ref());
    env.reset(Some(1), &mut obs).unwrap();
    let before = env.state();
    let short = env.step(&[0.1, 0.2], &mut obs).unwrap_err();
    assert!(matches!(
        short,
        pofd_core::Error::ActionLength {
            expected: 3,
            got: 2,
            ..
        }
    ));
    let nan = env.step(&[0.1, f64::NAN, 0.0], &mut obs).unwrap_err();
    assert!(nan.to_string().contains("entry 1"), "{nan}");
    let inf = env.step(&[f64::INFINITY, 0.0, 0.0], &mut obs).unwrap_err();
    assert!(matches!(
        inf,
        pofd_core::Error::NonFiniteAction { index: 0, .. }
    ));
    assert_eq!(env.state(), before);
    assert_eq!(env.elapsed_steps(), 0);

    let mut cartpole = envs::make("CartPole-v1").unwrap();
    let mut obs = obs_for(cartpole.as_ref());
    cartpole.reset(Some(0), &mut obs).unwrap();
    for bad in [[2.0], [0.5], [-1.0]] {
        assert!(cartpole.step(&bad, &mut obs).is_err(), "{bad:?}");
    }
    assert!(cartpole.step(&[1.0], &mut obs).is_ok());
}

#[test]
fn seeded_resets_repeat_and_unseeded_resets_continue_the_generator() {
    let mut a = envs::make("Walker2d-v4").unwrap();
    let mut b = envs::make("Walker2d-v4").unwrap();
    let (mut oa, mut ob) = (obs_for(a.as_ref()), obs_for(b.as_ref()));
    a.reset(Some(7), &mut oa).unwrap();
    b.reset(Some(7), &mut ob).unwrap();
    assert_eq!(oa, ob);
    a.reset(None, &mut oa).unwrap();
    b.reset(None, &mut ob).unwrap();
    assert_eq!(oa, ob, "the same seed gives the same sequence of episodes");
    let first = oa.clone();
    a.reset(Some(8), &mut oa).unwrap();
    assert_ne!(oa, first);
    // The reset distribution of Walker2d: init_qpos + U(-5e-3, 5e-3).
    assert!((oa[0] - 1.25).abs() <= 5e-3, "{oa:?}");
}

#[test]
fn the_time_limit_truncates_on_the_last_step_only() {
    let mut env = envs::make("Reacher-v4").unwrap();
    let mut obs = obs_for(env.as_ref());
    env.reset(Some(0), &mut obs).unwrap();
    for t in 1..=50 {
        let step = env.step(&[0.1, -0.1], &mut obs).unwrap();
        assert_eq!(step.truncated, t == 50, "step {t}");
        assert!(!step.terminated);
    }
    let mut cheetah = envs::make("HalfCheetah-v4").unwrap();
    let mut obs = obs_for(cheetah.as_ref());
    cheetah.reset(Some(0), &mut obs).unwrap();
    let truncations: Vec<usize> = (1..=1000)
        .filter(|_| cheetah.step(&[0.0; 6], &mut obs).unwrap().truncated)
        .collect();
    assert_eq!(truncations, [1000]);
}

#[test]
fn an_unstable_simulation_truncates_the_episode_with_a_warning() {
    let mut env = envs::make("Hopper-v4").unwrap();
    let mut obs = obs_for(env.as_ref());
    // A velocity beyond MuJoCo's mjMAXVAL (1e10) makes it flag "bad qvel" and reset the data.
    let state = SimState::Mujoco {
        qpos: vec![0.0, 1.25, 0.0, 0.0, 0.0, 0.0],
        qvel: vec![0.0, 0.0, 0.0, 2e10, 0.0, 0.0],
        qacc_warmstart: None,
        time: 0.0,
    };
    env.reset_to(&state, &mut obs).unwrap();
    let step = env.step(&[0.0; 3], &mut obs).unwrap();
    let warning = step.warning.expect("MuJoCo's warning is surfaced");
    assert!(warning.kind.starts_with("bad"), "{warning:?}");
    assert!(
        step.truncated,
        "the episode cannot go on after MuJoCo reset its state"
    );
    assert!(obs.iter().all(|x| x.is_finite()), "{obs:?}");
    // The next episode runs normally.
    env.reset(Some(0), &mut obs).unwrap();
    let step = env.step(&[0.0; 3], &mut obs).unwrap();
    assert!(step.warning.is_none() && !step.truncated);
}

#[test]
fn a_saved_state_continues_bit_for_bit() {
    // Humanoid's PGS solver does not converge, so this also checks that qacc_warmstart is
    // part of the state (without it qvel differs by up to 6e-5).
    for id in ["Humanoid-v4", "Hopper-v4", "HalfCheetah-v4"] {
        let mut env = envs::make(id).unwrap();
        let mut obs = obs_for(env.as_ref());
        env.reset(Some(3), &mut obs).unwrap();
        let a = vec![0.05; env.spec().action_dim()];
        for _ in 0..5 {
            env.step(&a, &mut obs).unwrap();
        }
        let saved = env.state();
        env.step(&a, &mut obs).unwrap();
        let (expected_state, expected_obs) = (env.state(), obs.clone());

        let mut restored = envs::make(id).unwrap();
        let mut obs2 = obs_for(restored.as_ref());
        restored.reset_to(&saved, &mut obs2).unwrap();
        restored.step(&a, &mut obs2).unwrap();
        assert_eq!(restored.state(), expected_state, "{id}");
        assert_eq!(obs2, expected_obs, "{id}");
    }
}

#[test]
fn bad_states_are_refused_with_the_field_named() {
    let mut env = envs::make("Hopper-v4").unwrap();
    let mut obs = obs_for(env.as_ref());
    let classic = SimState::Classic {
        state: vec![0.0; 4],
    };
    assert!(matches!(
        env.reset_to(&classic, &mut obs),
        Err(pofd_core::Error::StateKind { .. })
    ));
    let short = SimState::Mujoco {
        qpos: vec![0.0; 5],
        qvel: vec![0.0; 6],
        qacc_warmstart: None,
        time: 0.0,
    };
    let err = env.reset_to(&short, &mut obs).unwrap_err().to_string();
    assert!(
        err.contains("qpos") && err.contains('5') && err.contains('6'),
        "{err}"
    );
    let nan = SimState::Mujoco {
        qpos: vec![0.0; 6],
        qvel: vec![f64::NAN; 6],
        qacc_warmstart: None,
        time: 0.0,
    };
    assert!(
        env.reset_to(&nan, &mut obs)
            .unwrap_err()
            .to_string()
            .contains("qvel")
    );
    let mut cartpole = envs::make("CartPole-v1").unwrap();
    let mut obs = obs_for(cartpole.as_ref());
    let wrong = SimState::Classic {
        state: vec![0.0; 3],
    };
    assert!(cartpole.reset_to(&wrong, &mut obs).is_err());
    let mut small = vec![0.0; 3];
    assert!(matches!(
        cartpole.reset(Some(0), &mut small),
        Err(pofd_core::Error::ObsBuffer {
            expected: 4,
            got: 3,
            ..
        })
    ));
}

#[test]
fn cartpole_pays_nothing_for_steps_after_termination() {
    let mut env = envs::make("CartPole-v1").unwrap();
    let mut obs = obs_for(env.as_ref());
    env.reset_to(
        &SimState::Classic {
            state: vec![2.39, 1.0, 0.0, 0.0],
        },
        &mut obs,
    )
    .unwrap();
    let first = env.step(&[1.0], &mut obs).unwrap();
    assert!(first.terminated);
    assert_eq!(first.reward, 1.0);
    let after = env.step(&[1.0], &mut obs).unwrap();
    assert!(after.terminated);
    assert_eq!(after.reward, 0.0);
}

#[test]
fn model_files_load_from_disk_with_errors_surfaced() {
    let dir = std::env::temp_dir().join(format!("pofd-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("hopper.xml");
    std::fs::write(&good, envs::model_xml("Hopper-v4").unwrap()).unwrap();
    let model = pofd_actor::mujoco::Model::from_xml_file(&good).unwrap();
    assert_eq!(model.nq(), 6);
    let bad = dir.join("broken.xml");
    std::fs::write(&bad, "<mujoco><worldbody><geom type='sphere'/></worldbody>").unwrap();
    let err = pofd_actor::mujoco::Model::from_xml_file(&bad)
        .err()
        .unwrap();
    assert!(matches!(err, Error::ModelLoad { .. }), "{err}");
    assert!(err.to_string().contains("broken.xml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
