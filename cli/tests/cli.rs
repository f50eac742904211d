//! The `pofd` binary, run as a real process.

use std::process::{Command, Output};

fn pofd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pofd"))
        .args(args)
        .output()
        .expect("pofd runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn envs_lists_every_env_as_json() {
    let out = pofd(&["envs", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let rows: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let ids: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids.len(), 10);
    assert!(ids.contains(&"Humanoid-v4") && ids.contains(&"MountainCar-v0"));
    let hopper = &rows[2];
    assert_eq!(hopper["obs_dim"], 11);
    assert_eq!(hopper["paper_sparse"], "progress:1");
}

#[test]
fn bench_envs_prints_a_row_per_env_with_the_ratio() {
    let out = pofd(&[
        "bench",
        "envs",
        "--env",
        "Hopper-v4",
        "--env",
        "CartPole-v1",
        "--steps",
        "300",
        "--rounds",
        "1",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let rows: Vec<serde_json::Value> = stdout(&out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["env"], "Hopper-v4");
    assert!(rows[0]["ratio"].as_f64().unwrap() > 0.0);
    // Which MuJoCo ran: its version and the file the loader mapped, as the loader saw it.
    let library = rows[0]["mujoco"].as_str().unwrap();
    let file = library.strip_prefix("MuJoCo 2.2.2, ").expect(library);
    assert!(
        file.ends_with("libmujoco.so.2.2.2") && std::path::Path::new(file).exists(),
        "{library}"
    );
    assert!(
        rows[1]["ratio"].is_null(),
        "no bare loop for classic control"
    );
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let unknown = pofd(&["bench", "envs", "--env", "Hopper-v9", "--steps", "10"]);
    assert_eq!(unknown.status.code(), Some(1));
    let err = stderr(&unknown);
    assert!(
        err.contains("Hopper-v9") && err.contains("Hopper-v4"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    let zero = pofd(&["bench", "envs", "--rounds", "0"]);
    assert_eq!(zero.status.code(), Some(1));
    assert!(stderr(&zero).contains("--rounds"), "{}", stderr(&zero));

    let flag = pofd(&["bench", "envs", "--steps", "many"]);
    assert_eq!(flag.status.code(), Some(2), "clap's usage error");
    assert!(stderr(&flag).contains("--steps"));
}

#[test]
fn train_and_eval_round_trip_through_a_checkpoint() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-train-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let run = pofd(&[
        "train",
        "--env",
        "Hopper-v4",
        "--algo",
        "ppo",
        "--sparse",
        "progress:1",
        "--steps",
        "512",
        "--envs",
        "2",
        "--seed",
        "3",
        "--out",
        out,
        "--quiet",
        "--config",
        &write_config(
            &dir,
            "[ppo]\nrollout_steps = 128\nminibatch = 64\nepochs = 2\n\
             [policy]\ncritic_reward_state = true\n",
        ),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let rows = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(
        rows.lines().count(),
        2,
        "512 steps / (128 x 2) = 2 iterations"
    );
    let last: serde_json::Value = serde_json::from_str(rows.lines().last().unwrap()).unwrap();
    assert_eq!(last["env_steps"], 512);
    let ckpt = dir.join("final.ckpt");
    let eval = pofd(&[
        "eval",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--episodes",
        "3",
        "--json",
    ]);
    assert!(eval.status.success(), "{}", stderr(&eval));
    let e: serde_json::Value = serde_json::from_str(&stdout(&eval)).unwrap();
    assert_eq!(e["episodes"], 3);
    assert!(e["mean_return"].as_f64().unwrap().is_finite());
    assert!(e["std_return"].as_f64().is_some());
    assert!(
        e["mean_sparse_return"].as_f64().is_some(),
        "the run had a sparse reward"
    );
    // Its critic read the reward state: a run from it whose critic would not is refused.
    let branch = pofd(&[
        "train",
        "--preset",
        "none",
        "--env",
        "Hopper-v4",
        "--sparse",
        "progress:1",
        "--steps",
        "8192",
        "--from",
        ckpt.to_str().unwrap(),
        "--out",
        dir.join("branch").to_str().unwrap(),
    ]);
    assert_eq!(branch.status.code(), Some(1), "{}", stderr(&branch));
    assert!(
        stderr(&branch).contains("critic_reward_state must be as it was"),
        "{}",
        stderr(&branch)
    );

    // A corrupt checkpoint is an error, not a panic.
    let bad = dir.join("bad.ckpt");
    std::fs::write(&bad, b"POFDCKPT\x01\x00\x00\x00garbage").unwrap();
    let out = pofd(&["eval", "--checkpoint", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("bad.ckpt") && !stderr(&out).contains("panicked"));
    std::fs::remove_dir_all(&dir).ok();
}

fn write_config(dir: &std::path::Path, text: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("user.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn bad_training_input_names_what_is_wrong() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-bad-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    // Exit 1: the run refuses it. Exit 2: closed sets, refused by the command line itself,
    // naming the flag, the value and what it could be.
    let cases: [(&[&str], &str, i32); 12] = [
        (&["--algo", "pofd"], "needs demonstrations", 1),
        (
            &["--algo", "gail", "--demos", "/nonexistent.npz"],
            "/nonexistent.npz",
            1,
        ),
        (
            &["--algo", "pofd", "--demos", "builtin:mountaincar-v0"],
            "observation size 2, but CartPole-v1 has 4",
            1,
        ),
        (&["--demos", "builtin:walker"], "cartpole-v1", 1),
        (&["--preset", "walker"], "cartpole-sparse", 1),
        (&["--env", "Hopper-v4", "--sparse", "goal"], "goal", 1),
        (&["--sparse", "progress:"], "progress:UNIT", 1),
        (&["--env", "Hoper-v4"], "Hopper-v4", 1),
        (&["--algo", "rlpd"], "algo rlpd needs continuous actions", 1),
        (&["--algo", "td3"], "'td3' for '--algo <ALGO>'", 2),
        (&["--optimizer", "sgd"], "[possible values: ppo, trpo]", 2),
        (
            &["--backend", "cuda"],
            "[possible values: flex, ndarray]",
            2,
        ),
    ];
    for (args, needle, code) in cases {
        let mut full = vec!["train", "--out", out, "--steps", "4096"];
        full.extend_from_slice(args);
        let o = pofd(&full);
        assert_eq!(o.status.code(), Some(code), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    let cfg = write_config(&dir, "[ppo]\nlearning_rate = 0.1\n");
    let o = pofd(&["train", "--out", out, "--config", &cfg]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("learning_rate"), "{}", stderr(&o));
    let cfg = write_config(&dir, "optimizer = \"trpo\"\n[trpo]\nmax_kl = -1\n");
    let o = pofd(&["train", "--out", out, "--config", &cfg]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("trpo.max_kl"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn plot_draws_a_png_from_training_directories() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-plot-{}", std::process::id()));
    let mut runs = Vec::new();
    for seed in ["0", "1"] {
        let out = dir.join(format!("seed{seed}"));
        let o = pofd(&[
            "train",
            "--preset",
            "cartpole",
            "--steps",
            "2560",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        runs.push(out.to_str().unwrap().to_string());
    }
    let png = dir.join("curve.png");
    let o = pofd(&["plot", &runs[0], &runs[1], "--out", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 5_000);
    let missing = pofd(&[
        "plot",
        dir.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(
        stderr(&missing).contains("config.toml"),
        "{}",
        stderr(&missing)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn every_embedded_preset_is_a_valid_config() {
    let list = pofd(&["presets"]);
    assert!(list.status.success(), "{}", stderr(&list));
    let names: Vec<String> = stdout(&list)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect();
    for expected in [
        "cartpole",
        "cartpole-sparse",
        "mountaincar-sparse",
        "hopper",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} in {names:?}"
        );
    }
    for preset in &names {
        let dir = std::env::temp_dir().join(format!("pofd-preset-{preset}-{}", std::process::id()));
        // One iteration's worth of steps (humanoid's 8192, the largest batch of the presets)
        // runs the whole path, preset and builtin demonstrations included.
        let o = pofd(&[
            "train",
            "--preset",
            preset,
            "--steps",
            "8192",
            "--out",
            dir.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{preset}: {}", stderr(&o));
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn an_expert_short_of_its_return_fails_naming_it_and_keeps_its_checkpoint() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-short-{}", std::process::id()));
    // CartPole's episodes end at 500, so 600 is out of reach in any budget.
    let o = pofd(&[
        "expert",
        "--env",
        "CartPole-v1",
        "--stop-at-return",
        "600",
        "--steps",
        "4096",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("never reached 600 within 4096 env steps") && err.contains("raise --steps"),
        "{err}"
    );
    assert!(dir.join("final.ckpt").exists(), "the last policy is kept");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn expert_then_record_then_pofd_from_the_recording() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-demos-{}", std::process::id()));
    let path = |p: &str| dir.join(p).to_str().unwrap().to_string();
    // The insufficient expert stops as soon as the mean return of its last 10 episodes
    // reaches 30.
    let o = pofd(&[
        "expert",
        "--env",
        "CartPole-v1",
        "--stop-at-return",
        "30",
        "--out",
        &path("expert"),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let metrics = std::fs::read_to_string(dir.join("expert/metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(metrics.lines().last().unwrap()).unwrap();
    // final.ckpt is the policy that collected the last iteration's episodes (whose last 10
    // reached 30), not the update after them.
    let final_ckpt =
        pofd_learner::checkpoint::Checkpoint::load(&dir.join("expert/final.ckpt")).unwrap();
    assert_eq!(
        final_ckpt.meta.iteration as u64 + 1,
        last["iteration"].as_u64().unwrap(),
        "{last}"
    );
    assert!(
        last["env_steps"].as_u64().unwrap() < 100_000,
        "stopped early: {last}"
    );
    let ckpt = path("expert/final.ckpt");
    let o = pofd(&[
        "record",
        "--checkpoint",
        &ckpt,
        "--episodes",
        "2",
        "--return-band",
        "15:80",
        "--out",
        &path("demo.npz"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let file = std::fs::File::open(dir.join("demo.npz")).unwrap();
    let mut npz = zip::ZipArchive::new(file).unwrap();
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut npz.by_name("ep_lens.npy").unwrap(), &mut bytes).unwrap();
    let header = String::from_utf8_lossy(&bytes[..bytes.len().min(128)]).into_owned();
    assert!(header.contains("(2,)"), "two episodes: {header}");
    // No episode of a 30-return policy lasts 480 steps: a clear error, no file.
    let o = pofd(&[
        "record",
        "--checkpoint",
        &ckpt,
        "--return-band",
        "480:500",
        "--max-tries",
        "20",
        "--out",
        &path("never.npz"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("after 20 tries"), "{}", stderr(&o));
    assert!(!dir.join("never.npz").exists());
    let o = pofd(&[
        "record",
        "--checkpoint",
        &ckpt,
        "--return-band",
        "80:15",
        "--out",
        &path("never.npz"),
    ]);
    assert!(stderr(&o).contains("LO <= HI"), "{}", stderr(&o));
    // POfD and GAIL train from the recording; D's statistics land in metrics.jsonl.
    for algo in ["pofd", "gail"] {
        let o = pofd(&[
            "train",
            "--preset",
            "cartpole-sparse",
            "--algo",
            algo,
            "--demos",
            &path("demo.npz"),
            "--bc-epochs",
            "2",
            "--steps",
            "2560",
            "--out",
            &path(algo),
        ]);
        assert!(o.status.success(), "{algo}: {}", stderr(&o));
        assert!(stderr(&o).contains("behavioural cloning"), "{}", stderr(&o));
        let metrics = std::fs::read_to_string(dir.join(algo).join("metrics.jsonl")).unwrap();
        let rows: Vec<serde_json::Value> = metrics
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(rows.len(), 10);
        for row in &rows {
            let d = &row["discriminator"];
            for key in ["loss", "policy_accuracy", "expert_accuracy", "mean_shaping"] {
                assert!(d[key].as_f64().unwrap().is_finite(), "{algo} {key}: {row}");
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_started_from_another_runs_checkpoint_carries_on_its_steps_under_its_own_config() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-from-{}", std::process::id()));
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let train = |extra: &[&str]| {
        // The defaults' 2048 steps an iteration, not the env's tuned preset.
        let mut args = vec!["train", "--preset", "none", "--env", "CartPole-v1"];
        args.extend_from_slice(extra);
        pofd(&args)
    };
    let parent = train(&["--steps", "4096", "--out", &path("parent"), "--quiet"]);
    assert!(parent.status.success(), "{}", stderr(&parent));
    let ckpt = path("parent/final.ckpt");
    // Another seed makes another config: --resume would refuse it, --from takes it.
    let branch = train(&[
        "--seed",
        "7",
        "--steps",
        "8192",
        "--from",
        &ckpt,
        "--out",
        &path("branch"),
    ]);
    assert!(branch.status.success(), "{}", stderr(&branch));
    assert!(
        stderr(&branch).contains("starting from") && stderr(&branch).contains("4096 env steps"),
        "{}",
        stderr(&branch)
    );
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("branch/metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2, "two more iterations of 2048 steps");
    assert_eq!(rows[0]["iteration"], 3);
    assert_eq!(rows[1]["env_steps"], 8192);
    // Iterations of another size: the budget is counted in env steps, not iterations.
    let bigger = dir.join("bigger.toml");
    std::fs::write(&bigger, "[ppo]\nrollout_steps = 4096\n").unwrap();
    let (config, out) = (bigger.to_str().unwrap(), path("bigger"));
    let branch = train(&[
        "--config", config, "--steps", "12288", "--from", &ckpt, "--out", &out,
    ]);
    assert!(branch.status.success(), "{}", stderr(&branch));
    let steps: Vec<u64> = std::fs::read_to_string(dir.join("bigger/metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["env_steps"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(
        steps,
        [8192, 12288],
        "two iterations of 4096 after the parent's 4096"
    );
    // A budget the checkpoint has used already (no whole iteration left), and a checkpoint of
    // another env, are refused.
    let used = train(&["--steps", "5000", "--from", &ckpt, "--out", &path("used")]);
    assert_eq!(used.status.code(), Some(1), "{}", stderr(&used));
    assert!(
        stderr(&used).contains("leaves no iteration of 2048"),
        "{}",
        stderr(&used)
    );
    let other = pofd(&[
        "train",
        "--env",
        "MountainCar-v0",
        "--steps",
        "8192",
        "--from",
        &ckpt,
        "--out",
        &path("other"),
    ]);
    assert_eq!(other.status.code(), Some(1), "{}", stderr(&other));
    assert!(
        stderr(&other).contains("cannot start from"),
        "{}",
        stderr(&other)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_second_process_on_a_run_directory_in_use_is_refused_and_the_first_is_untouched() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-lock-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let args = [
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "100000000",
        "--resume",
        "--out",
        out,
        "--quiet",
    ];
    /// Kills the long run however the test ends, so a failed assertion leaks no process.
    struct KillOnDrop(std::process::Child);
    impl Drop for KillOnDrop {
        fn drop(&mut self) {
            self.0.kill().ok();
            self.0.wait().ok();
        }
    }
    let mut first = KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_pofd"))
            .args(args)
            .spawn()
            .unwrap(),
    );
    // The first run holds the directory once it writes metrics.
    let metrics = dir.join("metrics.jsonl");
    let started = std::time::Instant::now();
    while !metrics.exists() {
        assert!(
            started.elapsed().as_secs() < 60,
            "the first run never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // A short budget: without the lock it would finish, not hang.
    let mut short = args;
    short[4] = "2048";
    let second = pofd(&short);
    assert_eq!(second.status.code(), Some(1), "{}", stderr(&second));
    assert!(
        stderr(&second).contains("in use by another pofd process"),
        "{}",
        stderr(&second)
    );
    assert!(
        first.0.try_wait().unwrap().is_none(),
        "the first run goes on"
    );
    drop(first);
    // Killed, the first process no longer holds it: the directory is free again.
    let third = pofd(&[
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "2048",
        "--overwrite",
        "--out",
        out,
        "--quiet",
    ]);
    assert!(third.status.success(), "{}", stderr(&third));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn train_keeps_the_best_policy_and_a_new_run_drops_an_earlier_ones() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-best-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let train = |steps: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--env",
            "CartPole-v1",
            "--steps",
            steps,
            "--out",
            out,
            "--quiet",
        ];
        args.extend_from_slice(extra);
        pofd(&args)
    };
    let run = train("20480", &[]);
    assert!(run.status.success(), "{}", stderr(&run));
    let best = dir.join("best.ckpt");
    let eval = pofd(&[
        "eval",
        "--checkpoint",
        best.to_str().unwrap(),
        "--episodes",
        "2",
    ]);
    assert!(eval.status.success(), "{}", stderr(&eval));
    // 64 steps end too few episodes to call any policy the best: the earlier run's best.ckpt
    // must not pass for this run's.
    let config = write_config(
        &dir,
        "[ppo]\nrollout_steps = 64\nminibatch = 64\nepochs = 1\n",
    );
    // A new run into the directory of another is refused unless told to replace it.
    let refused = train("64", &["--config", &config]);
    assert_eq!(refused.status.code(), Some(1));
    assert!(
        stderr(&refused).contains("holds a run already") && best.exists(),
        "{}",
        stderr(&refused)
    );
    let short = train("64", &["--config", &config, "--overwrite"]);
    assert!(short.status.success(), "{}", stderr(&short));
    assert!(!best.exists(), "a best.ckpt from the earlier run");
    std::fs::remove_dir_all(&dir).ok();
}

/// `pofd presets | head -1`: once the reader of its output is gone, pofd ends quietly with
/// 141 (as a program SIGPIPE ends) instead of a panic's backtrace.
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    for args in [&["presets"][..], &["envs"]] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(env!("CARGO_BIN_EXE_pofd"))
            .args(args)
            .stdout(writer)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(141), "{args:?}: {}", stderr(&out));
        assert!(!stderr(&out).contains("panicked"), "{}", stderr(&out));
    }
}

/// The benchmarks run their rows over rounds and print a row per trainer or run, with the
/// median and every round's figure (the JSON lines a table is made from).
#[test]
fn benchmarks_interleave_their_rows_over_rounds() {
    let train = pofd(&[
        "bench",
        "train",
        "--env",
        "CartPole-v1",
        "--algos",
        "ppo,pofd",
        "--iterations",
        "1",
        "--rounds",
        "2",
        "--json",
    ]);
    assert!(train.status.success(), "{}", stderr(&train));
    let rows: Vec<serde_json::Value> = stdout(&train)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    for row in &rows {
        let (lo, mid, hi) = (
            row["steps_per_s_min"].as_f64().unwrap(),
            row["steps_per_s"].as_f64().unwrap(),
            row["steps_per_s_max"].as_f64().unwrap(),
        );
        assert!(0.0 < lo && lo <= mid && mid <= hi, "{row}");
    }
    assert_eq!(rows[0]["ratio_to_ppo"], 1.0);

    let up = pofd(&[
        "bench",
        "up",
        "--preset",
        "cartpole-sparse",
        "--steps",
        "2048",
        "--actors",
        "1",
        "--rounds",
        "2",
        "--chunks",
        "20",
        "--json",
    ]);
    assert!(up.status.success(), "{}", stderr(&up));
    let lines: Vec<serde_json::Value> = stdout(&up)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let runs: Vec<&str> = lines.iter().filter_map(|l| l["run"].as_str()).collect();
    assert_eq!(
        runs,
        ["train (in-process)", "up, 1 actor", "up, 1 gRPC actor"]
    );
    for l in lines.iter().filter(|l| l["run"].is_string()) {
        assert_eq!(
            l["env_steps_per_s_rounds"].as_array().unwrap().len(),
            2,
            "{l}"
        );
    }
    assert!(
        lines.last().unwrap()["transport"]["shm_us_per_chunk"]
            .as_f64()
            .unwrap()
            > 0.0
    );

    let learner = pofd(&[
        "bench",
        "learner",
        "--preset",
        "cartpole-sparse",
        "--threads",
        "1,2",
        "--iterations",
        "2",
        "--rounds",
        "2",
        "--json",
    ]);
    assert!(learner.status.success(), "{}", stderr(&learner));
    let rows: Vec<serde_json::Value> = stdout(&learner)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let threads: Vec<u64> = rows
        .iter()
        .map(|r| r["threads"].as_u64().unwrap())
        .collect();
    assert_eq!(threads, [1, 2]);
    for row in &rows {
        let (lo, mid, hi) = (
            row["absorbable_steps_per_s_min"].as_f64().unwrap(),
            row["absorbable_steps_per_s"].as_f64().unwrap(),
            row["absorbable_steps_per_s_max"].as_f64().unwrap(),
        );
        assert!(0.0 < lo && lo <= mid && mid <= hi, "{row}");
        assert!(row["actors_at_saturation"].as_f64().unwrap() > 0.0, "{row}");
    }
    assert!(rows[0]["ratio_to_one_thread"].is_null());
    assert!(rows[1]["ratio_to_one_thread"].as_f64().unwrap() > 0.0);
    let zero = pofd(&["bench", "learner", "--threads", "0"]);
    assert_eq!(zero.status.code(), Some(1), "{}", stderr(&zero));
    assert!(stderr(&zero).contains("--threads"), "{}", stderr(&zero));
}

/// A token file others can read is warned about; an empty one is refused, naming it.
#[test]
fn token_files_are_checked() {
    use std::io::{BufRead, BufReader};
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("pofd-cli-token-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let token = dir.join("token");
    let serve = |mode: u32| {
        std::fs::write(&token, "s3cret\n").unwrap();
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(mode)).unwrap();
        let mut store = Command::new(env!("CARGO_BIN_EXE_pofd"))
            .args(["demo-store", "--listen", "127.0.0.1:0", "--token-file"])
            .arg(&token)
            .arg("--data")
            .arg(dir.join("store"))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(store.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(line.contains("listening"), "{line}");
        store.kill().unwrap();
        stderr(&store.wait_with_output().unwrap())
    };
    let loose = serve(0o644);
    assert!(
        loose.contains("can be read by other users (mode 644)"),
        "{loose}"
    );
    let tight = serve(0o600);
    assert!(!tight.contains("warning"), "{tight}");
    std::fs::write(&token, "\n").unwrap();
    let empty = pofd(&["demos", "ls", "--token-file", token.to_str().unwrap()]);
    assert_eq!(empty.status.code(), Some(1));
    assert!(stderr(&empty).contains("is empty"), "{}", stderr(&empty));
    std::fs::remove_dir_all(&dir).ok();
}
