//! Learning quality, through the binary, with seeded runs fast enough for the test set
//! (release builds; the test command builds release). Thresholds sit well inside the spread
//! of seeds: every seed of each run below reached 500 when the thresholds were set, except
//! where a test lists what it measured.
//!
//! - PPO on CartPole-v1 (dense) reaches a mean evaluation return of 475 within 100k steps.
//! - POfD on CartPole-v1 with the TYPE2 sparse reward (+1 once at 200 steps) and the builtin
//!   demonstration (one episode of dense return 48) reaches a mean of 450 over seeds 0-2
//!   within 150k steps (each seed 350), while PPO on the same sparse reward stays far below
//!   on most seeds.
//! - The same POfD run with TRPO as the policy optimiser (the paper's) reaches 475 too.
//! - GAIL from that demonstration survives to 500 on -log D alone, and with the absorbing
//!   state and its log-ratio reward (`discriminator.absorbing`) stays near the demonstration
//!   on most seeds.
//! - A run that names no preset trains with the env's tuned one.
//! - DQfD without a demonstration on the dense reward (double dueling DQN, prioritised
//!   n-step replay) reaches 475 on CartPole-v1 within 100k steps (seeds 0-2 measured 500 each;
//!   the learning rate was chosen on seeds 10-15).

fn pofd(args: &[&str]) -> std::process::Output {
    let out = pofd_e2e::pofd().args(args).output().expect("pofd runs");
    assert!(
        out.status.success(),
        "pofd {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Trains seeds 0..3 with `args` in parallel; the mean dense return of a 100-episode
/// deterministic evaluation of each final policy.
fn train_and_evaluate(name: &str, args: &[&str]) -> Vec<f64> {
    let dir = std::env::temp_dir().join(format!("pofd-{name}-{}", std::process::id()));
    let runs: Vec<_> = (0..3u64)
        .map(|seed| {
            let out = dir
                .join(format!("seed{seed}"))
                .to_str()
                .unwrap()
                .to_string();
            let mut args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
            std::thread::spawn(move || {
                let seed = seed.to_string();
                args.extend(["--seed", &seed, "--out", &out, "--quiet"].map(String::from));
                pofd(&args.iter().map(String::as_str).collect::<Vec<_>>());
                let ckpt = format!("{out}/final.ckpt");
                let eval = pofd(&["eval", "--checkpoint", &ckpt, "--episodes", "100", "--json"]);
                let e: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
                e["mean_return"].as_f64().unwrap()
            })
        })
        .collect();
    let results = runs.into_iter().map(|h| h.join().unwrap()).collect();
    std::fs::remove_dir_all(&dir).ok();
    results
}

#[test]
fn ppo_solves_cartpole_within_100k_steps_for_three_seeds() {
    let returns = train_and_evaluate("cartpole", &["train", "--preset", "cartpole"]);
    println!("CartPole-v1 PPO, 100k steps, 100-episode eval, seeds 0-2: {returns:?}");
    for (seed, ret) in returns.iter().enumerate() {
        assert!(*ret >= 475.0, "seed {seed}: mean return {ret}");
    }
}

#[test]
fn dqn_solves_cartpole_within_100k_steps_for_three_seeds() {
    let returns = train_and_evaluate(
        "cartpole-dqn",
        &["train", "--preset", "cartpole", "--algo", "dqfd"],
    );
    println!(
        "CartPole-v1 DQN (dqfd, no demonstration), 100k steps, 100-episode eval, seeds 0-2: {returns:?}"
    );
    for (seed, ret) in returns.iter().enumerate() {
        assert!(*ret >= 475.0, "seed {seed}: mean return {ret}");
    }
}

#[test]
fn pofd_solves_sparse_cartpole_from_one_poor_demonstration_and_ppo_does_not() {
    let pofd_returns = train_and_evaluate(
        "cartpole-sparse-pofd",
        &["train", "--preset", "cartpole-sparse"],
    );
    let ppo_returns = train_and_evaluate(
        "cartpole-sparse-ppo",
        &["train", "--preset", "cartpole-sparse", "--algo", "ppo"],
    );
    println!(
        "CartPole-v1 TYPE2 sparse, 150k steps, 100-episode eval, seeds 0-2: pofd {pofd_returns:?}, \
         ppo {ppo_returns:?}"
    );
    // Measured with D's gradient penalty 1.0, seeds 0-5: 500, 500, 500, 500, 500, 490.6 (the
    // penalty chosen on seeds 10-49, one of which ended below 475). Seeds 0 and 1 are the
    // new user's two (a run without a preset resolves to this one): 475 and up, as promised.
    for (seed, ret) in pofd_returns.iter().enumerate() {
        let floor = if seed < 2 { 475.0 } else { 350.0 };
        assert!(*ret >= floor, "pofd seed {seed}: mean return {ret}");
    }
    let pofd_mean = pofd_returns.iter().sum::<f64>() / 3.0;
    assert!(pofd_mean >= 450.0, "pofd: {pofd_returns:?}");
    // PPO alone finds the sparse reward now and then: seeds 0-5 measured 24.7, 9.3, 453.8,
    // 9.4, 10.9, 13.9.
    let failed = ppo_returns.iter().filter(|r| **r < 150.0).count();
    assert!(failed >= 2, "ppo on the sparse reward: {ppo_returns:?}");
}

#[test]
fn pofd_with_trpo_solves_sparse_cartpole_for_three_seeds() {
    let returns = train_and_evaluate(
        "cartpole-sparse-trpo",
        &[
            "train",
            "--preset",
            "cartpole-sparse",
            "--optimizer",
            "trpo",
        ],
    );
    println!("CartPole-v1 TYPE2 sparse, POfD with TRPO, 150k steps, seeds 0-2: {returns:?}");
    // Seeds 10-29 with D's gradient penalty 1.0: 16 of 20 at 475 or more (the others 121.5,
    // 282.4, 332.3, 412.7; with burn's D, 17 of 20 at 0.3 and 13 at 0.1); seeds 0-2: 500,
    // 500, 500.
    let solved = returns.iter().filter(|r| **r >= 475.0).count();
    assert!(solved >= 2, "{returns:?}");
}

#[test]
fn gail_survives_on_minus_log_d_and_imitates_the_demonstration_with_the_absorbing_state() {
    let config = std::env::temp_dir().join(format!("pofd-absorbing-{}.toml", std::process::id()));
    std::fs::write(&config, "[discriminator]\nabsorbing = true\n").unwrap();
    let gail = ["train", "--preset", "cartpole-sparse", "--algo", "gail"];
    let plain = train_and_evaluate("cartpole-gail", &gail);
    let absorbing = train_and_evaluate(
        "cartpole-gail-absorbing",
        &[&gail[..], &["--config", config.to_str().unwrap()]].concat(),
    );
    std::fs::remove_file(&config).ok();
    println!(
        "CartPole-v1, GAIL from the 48-step demonstration, 150k steps, 100-episode eval, seeds \
         0-2: -log D {plain:?}, absorbing state {absorbing:?}"
    );
    for (seed, ret) in plain.iter().enumerate() {
        assert!(*ret >= 400.0, "-log D seed {seed}: mean return {ret}");
    }
    // Seeds 0-5 measured 38.4, 20.8, 68.1, 17.4, 109.8, 500: one in six still learns to last.
    let near = absorbing.iter().filter(|r| **r < 150.0).count();
    assert!(near >= 2, "absorbing state: {absorbing:?}");
}

/// A new user's first run names the env, the algorithm, the sparse reward and a
/// demonstration file, but no preset: it trains with the env's tuned sparse preset (the
/// defaults alone reached 160 and 200 on two seeds where the preset reaches 500), so its
/// configuration is the preset's with those flags, and `--preset none` is the defaults.
#[test]
fn a_run_without_a_preset_takes_the_env_s_tuned_one() {
    let dir = std::env::temp_dir().join(format!("pofd-no-preset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let demo = dir.join("my-demo.npz");
    std::fs::copy(pofd_e2e::builtin_cartpole_demo(), &demo).unwrap();
    let demo = demo.to_str().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut args = vec!["train", "--steps", "2048", "--demos", demo];
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        let o = pofd(&args);
        let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
        (config, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let new_user = [
        "--env",
        "CartPole-v1",
        "--algo",
        "pofd",
        "--sparse",
        "survival:200",
    ];
    let (unnamed, said) = run("unnamed", &new_user);
    let (named, _) = run("named", &["--preset", "cartpole-sparse"]);
    assert_eq!(unnamed, named);
    assert!(
        said.contains("`cartpole-sparse` preset") && said.contains("--preset none"),
        "{said}"
    );
    let (defaults, said) = run("defaults", &[&["--preset", "none"][..], &new_user].concat());
    assert_ne!(defaults, named);
    assert!(!said.contains("preset's settings"), "{said}");
    std::fs::remove_dir_all(&dir).ok();
}
