//! `pofd reproduce`, small: one env, one seed, a short budget. It makes the demonstration,
//! trains and evaluates every method, writes the table and the PNG; a run killed in the
//! middle resumes from its latest checkpoint (its metrics continue, one row per iteration),
//! a finished run is not redone, and a run another process holds is left to it, then waited for.

use std::process::Command;
use std::time::{Duration, Instant};

fn reproduce(out: &str, methods: &str) -> Command {
    reproduce_with_budget(out, methods, "40000")
}

fn reproduce_with_budget(out: &str, methods: &str, budget: &str) -> Command {
    let mut cmd = reproduce_saying_what_it_does(out, methods, budget);
    cmd.arg("--quiet");
    cmd
}

fn reproduce_saying_what_it_does(out: &str, methods: &str, budget: &str) -> Command {
    let mut cmd = pofd_e2e::pofd();
    cmd.args([
        "reproduce",
        "--env",
        "cartpole",
        "--methods",
        methods,
        "--seeds",
        "1",
        "--budget",
        budget,
        "--episodes",
        "20",
        "--out",
        out,
    ]);
    cmd
}

/// `dir` renamed to `dir-SUFFIX`.
fn moved(dir: &std::path::Path, suffix: &str) -> std::path::PathBuf {
    let to = std::path::PathBuf::from(format!("{}-{suffix}", dir.display()));
    std::fs::rename(dir, &to).unwrap();
    to
}

fn metric_rows(metrics: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(metrics)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn iterations(metrics: &std::path::Path) -> Vec<u64> {
    metric_rows(metrics)
        .iter()
        .map(|r| r["iteration"].as_u64().unwrap())
        .collect()
}

#[test]
fn reproduce_builds_the_table_resumes_a_killed_run_and_never_redoes_a_finished_one() {
    let dir = std::env::temp_dir().join(format!("pofd-reproduce-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let run = dir.join("cartpole/pofd/seed0");

    // Kill the pofd run once it has a checkpoint to resume from.
    let mut first = reproduce(out, "pofd").spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !run.join("latest.ckpt").exists() {
        assert!(Instant::now() < deadline, "no latest.ckpt");
        assert!(
            first.try_wait().unwrap().is_none(),
            "finished before the kill"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(!run.join("result.json").exists());
    let before = iterations(&run.join("metrics.jsonl")).len();
    // The rows up to the checkpoint (iteration 10: the default cadence) carry wall-clock
    // timings: a resumed run keeps them as they were, a restarted one would write them anew.
    let head = |text: String| text.lines().take(10).collect::<Vec<_>>().join("\n");
    let kept = head(std::fs::read_to_string(run.join("metrics.jsonl")).unwrap());

    // Between sittings DIR moves (another disk, another machine): its runs are the same runs,
    // resumed and kept where they now lie, though their configs name the old demo.npz.
    let dir = moved(&dir, "resumed");
    let (out, run) = (dir.to_str().unwrap(), dir.join("cartpole/pofd/seed0"));
    let second = reproduce(out, "ppo-sparse,pofd").output().unwrap();
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    let rows = iterations(&run.join("metrics.jsonl"));
    let expected: Vec<u64> = (1..=rows.len() as u64).collect();
    assert_eq!(rows, expected, "one row per iteration across the kill");
    assert!(rows.len() > before && rows.len() == 40000 / 256);
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    assert_eq!(
        head(metrics),
        kept,
        "resumed from the checkpoint, not restarted"
    );
    // Each row's rate counts its own iteration's steps; the first row after the resume
    // must not count the steps taken before the kill (that is 11 iterations' steps or more
    // over one's seconds: 10x leaves room for rows slowed by tests running beside).
    let mut rates: Vec<f64> = metric_rows(&run.join("metrics.jsonl"))
        .iter()
        .map(|r| r["steps_per_s"].as_f64().unwrap())
        .collect();
    rates.sort_by(f64::total_cmp);
    let median = rates[rates.len() / 2];
    assert!(
        rates.last().unwrap() < &(10.0 * median),
        "a row's steps/s far above the median {median}: {rates:?}"
    );

    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    // The raw data beside it rebuilds it alone, from anywhere, the run directories aside.
    let data = std::env::temp_dir().join(format!("pofd-data-{}.jsonl.gz", std::process::id()));
    std::fs::copy(dir.join("data.jsonl.gz"), &data).unwrap();
    let rebuilt = pofd_e2e::pofd()
        .args(["reproduce", "--table-only", data.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        rebuilt.status.success(),
        "{}",
        String::from_utf8_lossy(&rebuilt.stderr)
    );
    assert_eq!(String::from_utf8(rebuilt.stdout).unwrap(), table);
    std::fs::write(&data, b"not gzip").unwrap();
    let bad = pofd_e2e::pofd()
        .args(["reproduce", "--table-only", data.to_str().unwrap()])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && said.contains("line 1"), "{said}");
    std::fs::remove_file(&data).ok();
    let line = table
        .lines()
        .find(|l| l.starts_with("| CartPole-v1"))
        .unwrap();
    assert!(line.contains("| 49 / "), "the paper's demo column: {line}");
    assert!(line.contains("(1) |"), "one seed each: {line}");
    assert!(dir.join("cartpole/learning-curves.png").exists());
    let demo_return: f64 = line
        .split(" / ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((40.0..=55.0).contains(&demo_return), "{line}");
    // Below the means, every run on a line of its own, with its steps and seconds.
    for method in ["ppo-sparse", "pofd"] {
        let run_line = table
            .lines()
            .find(|l| l.starts_with(&format!("| CartPole-v1 | {method} | 0 |")))
            .unwrap_or_else(|| panic!("no line for {method} seed 0: {table}"));
        let cells: Vec<&str> = run_line.split(" | ").collect();
        assert_eq!(cells[6], "39936", "{run_line}");
        let wall: f64 = cells[7].trim_end_matches(" |").parse().unwrap();
        assert!(wall > 0.0, "{run_line}");
    }

    // Then each part of the goal: GAIL was not run.
    let goal = table
        .lines()
        .skip_while(|l| !l.starts_with("| env | POfD | PPO-sparse | GAIL |"))
        .find(|l| l.starts_with("| CartPole-v1 |"))
        .unwrap_or_else(|| panic!("no goal line: {table}"));
    let parts: Vec<&str> = goal.trim_matches(['|', ' ']).split(" | ").collect();
    assert_eq!(parts.len(), 5, "{goal}");
    // POfD by the rule, on its one seed of the five declared, with no expert to stand beside.
    assert!(
        ["met: ", "level: ", "short: "]
            .iter()
            .any(|v| parts[1].starts_with(v)),
        "{goal}"
    );
    assert!(parts[1].contains("95% CI ["), "{goal}");
    assert!(parts[1].ends_with("; 1 of 5 seeds"), "{goal}");
    assert!(
        parts[2].starts_with("met: ") || parts[2].starts_with("short: "),
        "{goal}"
    );
    assert_eq!(parts[3], "-", "{goal}");
    assert_eq!(parts[4], "-", "DQfD was not run: {goal}");

    // Everything is done: a third sitting, from where DIR has moved again, retrains nothing.
    let stamp = |p: &std::path::Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let done_at = stamp(&run.join("result.json"));
    let table = table.replace(out, &format!("{out}-finished"));
    let dir = moved(&dir, "finished");
    let (out, run) = (dir.to_str().unwrap(), dir.join("cartpole/pofd/seed0"));
    let result = run.join("result.json");
    let third = reproduce(out, "ppo-sparse,pofd").output().unwrap();
    assert!(
        third.status.success(),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );
    assert_eq!(stamp(&result), done_at);
    assert_eq!(
        std::fs::read_to_string(dir.join("table.md")).unwrap(),
        table
    );

    // Another demonstration at the same path is another run: pofd's is refused (listed under
    // the table), ppo-sparse's, which reads none, stands.
    let demo = dir.join("cartpole/demo.npz");
    let recorded = std::fs::read(&demo).unwrap();
    std::fs::copy(pofd_e2e::builtin_cartpole_demo(), &demo).unwrap();
    let swapped = reproduce(out, "ppo-sparse,pofd").output().unwrap();
    assert_eq!(swapped.status.code(), Some(1));
    let listed = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        listed.contains("another demonstration")
            && listed.contains("| CartPole-v1 | ppo-sparse | 0 |"),
        "{listed}"
    );
    assert_eq!(stamp(&result), done_at);
    std::fs::write(&demo, recorded).unwrap();

    // A trained run whose evaluation is missing is evaluated again, not retrained, and not
    // while another process holds the run (it is evaluating it).
    let trained_at = stamp(&run.join("final.ckpt"));
    std::fs::remove_file(&result).unwrap();
    let evaluating = std::fs::File::create(run.join("run.lock")).unwrap();
    evaluating.try_lock().unwrap();
    let fourth = reproduce_saying_what_it_does(out, "ppo-sparse,pofd", "40000")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    assert!(!result.exists(), "it evaluated a held run");
    drop(evaluating);
    let fourth = fourth.wait_with_output().unwrap();
    assert!(fourth.status.success());
    assert!(result.exists());
    // Over the 3 s it tried the held run twice or more (every 2 s), but said so once, and
    // announced the run once, when it held it, as the one run of the sitting without a
    // result (ppo-sparse has one).
    let said = String::from_utf8_lossy(&fourth.stderr);
    let lines = |pattern: &str| said.lines().filter(|l| l.contains(pattern)).count();
    assert_eq!(
        lines("CartPole-v1 pofd seed 0: waiting for the process"),
        1,
        "{said}"
    );
    assert_eq!(
        said.lines()
            .filter(|l| *l == "reproduce: CartPole-v1 pofd seed 0 (run 1 of 1 this sitting)")
            .count(),
        1,
        "{said}"
    );
    assert_eq!(stamp(&run.join("final.ckpt")), trained_at);

    // A run that another process is training (it holds the run's lock) is left to it while
    // this one does its own (the expert's, new), then waited for: when the holder ends
    // without finishing it, this process trains it, and its table is whole.
    let gail = dir.join("cartpole/gail/seed0");
    std::fs::create_dir_all(&gail).unwrap();
    let lock = std::fs::File::create(gail.join("run.lock")).unwrap();
    lock.try_lock().unwrap();
    let mut sharing = reproduce(out, "expert,ppo-sparse,gail,pofd")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let expert_done = dir.join("cartpole/expert/seed0/result.json");
    while !expert_done.exists() {
        assert!(
            sharing.try_wait().unwrap().is_none(),
            "it ended before the expert"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        sharing.try_wait().unwrap().is_none(),
        "it did not wait for the held run"
    );
    assert!(
        !gail.join("metrics.jsonl").exists(),
        "it trained a held run"
    );
    drop(lock);
    let shared = sharing.wait_with_output().unwrap();
    assert!(
        shared.status.success(),
        "{}",
        String::from_utf8_lossy(&shared.stderr)
    );
    let left = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        left.contains("| CartPole-v1 | pofd | 0 |") && left.contains("| CartPole-v1 | gail | 0 |"),
        "{left}"
    );
    // The dense expert is scored on the sparse reward too.
    let expert = left
        .lines()
        .find(|l| l.starts_with("| CartPole-v1 | expert | 0 |"))
        .unwrap();
    let sparse: f64 = expert.split(" | ").nth(4).unwrap().parse().unwrap();
    assert!((0.0..=1.0).contains(&sparse), "{expert}");

    // Another budget is another run: the finished one is not passed off as it.
    let refused = reproduce_with_budget(out, "pofd", "50000")
        .output()
        .unwrap();
    // The refusal is listed under the table (the other runs still make it) and fails the
    // command.
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("1 run(s) failed"));
    let listed = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        listed.contains("Runs that failed") && listed.contains("another configuration"),
        "{listed}"
    );

    let bad = reproduce(out, "pofd,dqn").output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("invalid value 'dqn' for '--methods"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The off-policy baselines are columns like the others: DQfD trains on CartPole from the
/// same demonstration, DDPGfD (continuous actions only) is not for it. Its seeds start where
/// --first-seed says.
#[test]
fn dqfd_has_its_column_and_ddpgfd_is_not_for_cartpole() {
    let dir = std::env::temp_dir().join(format!("pofd-reproduce-dqfd-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let done = reproduce_with_budget(out, "dqfd,ddpgfd", "20000")
        .args(["--first-seed", "3"])
        .output()
        .unwrap();
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    let row: Vec<&str> = table
        .lines()
        .find(|l| l.starts_with("| CartPole-v1"))
        .unwrap()
        .split(" | ")
        .collect();
    // env, demo, paper expert, paper POfD, expert, ppo-sparse, gail, pofd, dqfd, ddpgfd, ...
    assert_eq!(&row[4..8], ["-", "-", "-", "-"], "{table}");
    assert!(row[8].ends_with("(1)"), "{table}");
    assert_eq!(row[9], "n/a", "{table}");
    let run_line = table
        .lines()
        .find(|l| l.starts_with("| CartPole-v1 | dqfd | 3 |"))
        .unwrap_or_else(|| panic!("no line for dqfd seed 3: {table}"));
    assert!(run_line.contains("| 19968 |"), "{run_line}");
    assert!(table.contains("--seeds 1 --first-seed 3"), "{table}");
    assert!(dir.join("cartpole/dqfd/seed3/final.ckpt").exists());
    assert!(!dir.join("cartpole/dqfd/seed0").exists());
    assert!(!dir.join("cartpole/ddpgfd").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_demonstrator_another_process_trains_is_waited_for_not_skipped() {
    let dir = std::env::temp_dir().join(format!("pofd-reproduce-wait-{}", std::process::id()));
    let demonstrator = dir.join("cartpole/demonstrator");
    std::fs::create_dir_all(&demonstrator).unwrap();
    let lock = std::fs::File::create(demonstrator.join("run.lock")).unwrap();
    lock.try_lock().unwrap();
    let mut cmd = reproduce(dir.to_str().unwrap(), "pofd");
    let mut waiting = cmd.stderr(std::process::Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    if waiting.try_wait().unwrap().is_some() {
        let out = waiting.wait_with_output().unwrap();
        panic!("it did not wait: {}", String::from_utf8_lossy(&out.stderr));
    }
    assert!(!dir.join("cartpole/demo.npz").exists());
    // The holder ends without a demonstrator: the waiting process trains it and goes on.
    drop(lock);
    let out = waiting.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("cartpole/pofd/seed0/result.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}
