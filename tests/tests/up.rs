//! `pofd up` end to end: a demo store, a learner and two actors as real processes on this
//! host, over real shared memory and real gRPC, through crashes.

use std::process::Stdio;
use std::time::Duration;

use pofd_e2e::*;

fn act_version(policy: &str) -> Option<u64> {
    let out = pofd()
        .args([
            "policy",
            "--learner",
            policy,
            "--json",
            "act",
            "--obs",
            "0.01,0,0.02,0",
        ])
        .output()
        .ok()?;
    if !out.status.success() {
        return None; // the learner is restarting
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    let action = v["actions"][0][0].as_f64()?;
    assert!(action == 0.0 || action == 1.0, "a CartPole action: {v}");
    v["version"].as_u64()
}

#[test]
fn up_learns_sparse_cartpole_through_an_actor_and_a_learner_sigkill() {
    let dir = scratch("up");
    let run = format!("e2e-up-{}", std::process::id());
    let mut up = Reaped(
        up_cartpole_sparse(&run, 2)
            .arg("--out")
            .arg(&dir)
            .stderr(Stdio::piped())
            .spawn()
            .expect("pofd up starts"),
    );
    let up_pid = up.id();
    // Keep its log (progress, restarts, the learner's resume line) for the assertions.
    let (log, reader) = collect_lines(up.stderr.take().unwrap());
    let endpoints: serde_json::Value = wait_for(Duration::from_secs(60), "endpoints.json", || {
        serde_json::from_str(&std::fs::read_to_string(dir.join("endpoints.json")).ok()?).ok()
    });
    let policy = endpoints["policy"].as_str().unwrap().to_string();

    // The live policy answers with increasing versions while the run trains.
    let mut versions = Vec::new();
    wait_for(Duration::from_secs(120), "three policy versions", || {
        if let Some(v) = act_version(&policy)
            && versions.last() != Some(&v)
        {
            versions.push(v);
        }
        (versions.len() >= 3 && last_iteration(&dir) >= 100).then_some(())
    });
    assert!(
        versions.windows(2).all(|w| w[0] < w[1]),
        "versions answered in order: {versions:?}"
    );

    // SIGKILL of one actor: the run goes on and the supervisor starts a new one.
    let actor = child_with(up_pid, &["actor", "--actor-id 1"]).expect("actor 1 runs");
    kill(actor, "KILL");
    let before = last_iteration(&dir);
    let restarted = wait_for(Duration::from_secs(30), "a new actor 1", || {
        child_with(up_pid, &["actor", "--actor-id 1"]).filter(|&p| p != actor)
    });
    wait_for(
        Duration::from_secs(60),
        "iterations after the actor kill",
        || (last_iteration(&dir) >= before + 20).then_some(()),
    );

    // SIGKILL of the learner: its successor resumes from the newest checkpoint in the store.
    let learner = child_with(up_pid, &["learner"]).expect("the learner runs");
    wait_for(Duration::from_secs(60), "iteration 300", || {
        (last_iteration(&dir) >= 300).then_some(())
    });
    kill(learner, "KILL");
    let killed_at = last_iteration(&dir);
    let status = wait_for(Duration::from_secs(300), "pofd up to finish", || {
        up.try_wait().unwrap()
    });
    reader.join().unwrap();
    let log = log.lock().unwrap().clone();
    let tail = log[log.len().saturating_sub(30)..].join("\n");
    assert!(status.success(), "pofd up failed:\n{tail}");
    assert!(
        log.iter()
            .any(|l| l.contains("actor 1 exited") && l.contains("signal: 9")),
        "the supervisor saw the actor die:\n{tail}"
    );
    let resumed: u64 = log
        .iter()
        .find_map(|l| {
            l.strip_prefix(&format!("learner: resumed run {run} at iteration "))
                .and_then(|rest| rest.split(',').next())
                .and_then(|n| n.parse().ok())
        })
        .unwrap_or_else(|| panic!("no resume line:\n{tail}"));
    assert!(
        resumed + 10 >= killed_at && resumed <= killed_at && resumed >= 290,
        "resumed at {resumed}, killed at {killed_at} (checkpoints every 10 iterations)"
    );
    // The counters continued: one row per iteration, in order, to the end.
    let rows = metrics(&dir);
    let iterations: Vec<u64> = rows
        .iter()
        .map(|m| m["iteration"].as_u64().unwrap())
        .collect();
    assert_eq!(
        iterations,
        (1..=iterations.len() as u64).collect::<Vec<_>>()
    );
    let steps: Vec<u64> = rows
        .iter()
        .map(|m| m["env_steps"].as_u64().unwrap())
        .collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]) && *steps.last().unwrap() >= 149_000);

    // Nothing is left behind: no child processes, no shared memory of the run.
    assert!(!alive(restarted) && !alive(learner));
    assert!(children(up_pid).is_empty());
    assert_eq!(services_of(&run), Vec::<String>::new());
    assert!(dir.join("learning-curve.png").exists());

    assert_a_policy_learned(
        &dir,
        "pofd up cartpole-sparse, 2 actors, one actor and the learner SIGKILLed",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn up_stops_on_sigint_leaving_nothing_behind_and_the_same_command_resumes() {
    let dir = scratch("up-interrupt");
    let run = format!("e2e-interrupt-{}", std::process::id());
    let args = |steps: &str| {
        let mut cmd = up_cartpole_sparse(&run, 2);
        cmd.args(["--steps", steps, "--out"]).arg(&dir);
        cmd
    };
    let up = args("1000000").stderr(Stdio::piped()).spawn().unwrap();
    wait_for(Duration::from_secs(60), "iteration 30", || {
        (last_iteration(&dir) >= 30).then_some(())
    });
    let pids: Vec<u32> = children(up.id()).into_iter().map(|(p, _)| p).collect();
    assert_eq!(pids.len(), 4, "store, learner, 2 actors");
    kill(up.id(), "INT");
    let out = up.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // An interrupted run is not a finished one: 130, as a shell reports a SIGINT.
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("stopped; the run resumes"), "{err}");
    for p in pids {
        assert!(!alive(p), "child {p} outlived pofd up");
    }
    assert!(services_of(&run).is_empty(), "{:?}", services_of(&run));
    let stopped_at = last_iteration(&dir);
    assert!(stopped_at >= 30);

    // The same command carries on from the last checkpoint (every 10 iterations) to the end.
    let out = args("25600").output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let resumed = format!("learner: resumed run {run} at iteration ");
    let at: u64 = err
        .lines()
        .find_map(|l| l.strip_prefix(&resumed)?.split(',').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no resume line in {err}"));
    assert!(
        at + 10 >= stopped_at && at <= stopped_at,
        "resumed at {at}, stopped at {stopped_at}"
    );

    // Another configuration under the same run id is another run: the learner refuses the
    // store's checkpoint, saying why (under --quiet too), pofd up gives up, and the run's
    // files stand.
    let kept = |name: &str| std::fs::read(dir.join(name)).unwrap();
    let before = ["latest.ckpt", "config.toml", "metrics.jsonl"].map(kept);
    let out = args("25600")
        .args(["--seed", "7", "--quiet"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("run {run} (iteration "))
            && err.contains("was trained with another configuration (seed was ")
            && err.contains(", is 7) than this learner's"),
        "{err}"
    );
    assert_eq!(
        ["latest.ckpt", "config.toml", "metrics.jsonl"].map(kept),
        before
    );
    assert!(services_of(&run).is_empty(), "{:?}", services_of(&run));

    // The directory is this run's: another run id in it is refused before anything starts,
    // naming the run it holds, and without --run the same directory names its run.
    let other = format!("{run}-other");
    let out = up_cartpole_sparse(&other, 2)
        .args(["--steps", "25600", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("is the directory of run {run} ")) && err.contains(&other),
        "{err}"
    );
    assert_eq!(
        ["latest.ckpt", "config.toml", "metrics.jsonl"].map(kept),
        before
    );
    assert!(services_of(&other).is_empty(), "{:?}", services_of(&other));
    let out = pofd()
        .args(["up", "--preset", "cartpole-sparse", "--actors", "2"])
        .args(ON_FREE_PORTS)
        .args(["--steps", "25600", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains(&resumed), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn up_sigkilled_leaves_no_process_behind() {
    let dir = scratch("up-sigkill");
    let run = format!("e2e-sigkill-{}", std::process::id());
    let mut cmd = up_cartpole_sparse(&run, 1);
    let mut up = cmd
        .args(["--steps", "1000000", "--quiet", "--out"])
        .arg(&dir)
        .spawn()
        .unwrap();
    wait_for(Duration::from_secs(60), "iteration 3", || {
        (last_iteration(&dir) >= 3).then_some(())
    });
    let pids: Vec<(u32, String)> = children(up.id());
    assert_eq!(pids.len(), 3, "store, learner, actor: {pids:?}");
    kill(up.id(), "KILL");
    up.wait().unwrap();
    // Each child sees its parent gone within a poll and stops (the store finishes its
    // in-flight requests, the learner checkpoints).
    for (pid, role) in pids {
        wait_for(
            Duration::from_secs(20),
            &format!("{role} ({pid}) to exit"),
            || (!alive(pid)).then_some(()),
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn up_on_a_busy_port_fails_at_once_naming_it() {
    let dir = scratch("up-busy");
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let started = std::time::Instant::now();
    let out = pofd()
        .args([
            "up",
            "--preset",
            "cartpole-sparse",
            "--actors",
            "1",
            "--quiet",
        ])
        .args([
            "--store-listen",
            &addr,
            "--policy-listen",
            "127.0.0.1:0",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("--store-listen {addr} is not free")),
        "{err}"
    );
    // Before anything started: no child retried its bind for seconds.
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    std::fs::remove_dir_all(&dir).ok();
}
