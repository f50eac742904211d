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
