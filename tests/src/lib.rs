//! What the end-to-end tests share: the `pofd` binary of this build, the processes a
//! process started (from /proc), and waiting for files and conditions.
//!
//! The binary is the one cargo builds beside the test executables (`cargo nextest run
//! --workspace` builds it for the cli crate's own tests).

#![forbid(unsafe_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `target/<profile>/pofd`, next to `target/<profile>/deps/<this test>`.
pub fn pofd_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .map(|profile| profile.join("pofd"))
        .expect("target directory");
    assert!(
        bin.exists(),
        "{} is missing: build it first (cargo build --release -p pofd) or run the whole workspace",
        bin.display()
    );
    bin
}

/// The builtin CartPole demonstration of the checkout under test. From the runner's
/// CARGO_MANIFEST_DIR, not the compile-time one: CI reuses one target directory across clones
/// at different paths, and an unchanged test binary keeps the path of the clone that built it.
pub fn builtin_cartpole_demo() -> String {
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    let path = manifest.join("../demos/cartpole-v1.npz");
    path.to_str().expect("a UTF-8 path").to_string()
}

pub fn pofd() -> Command {
    Command::new(pofd_bin())
}

/// `pofd up` flags that put its demo store and PolicyService on free ports, so tests can
/// run side by side (the addresses are in the run directory's endpoints.json).
pub const ON_FREE_PORTS: [&str; 4] = [
    "--store-listen",
    "127.0.0.1:0",
    "--policy-listen",
    "127.0.0.1:0",
];

/// `pofd up --preset cartpole-sparse --actors N --run RUN` on free ports: the run the
/// end-to-end tests make (they add the run directory and what else they need).
pub fn up_cartpole_sparse(run: &str, actors: usize) -> Command {
    let mut cmd = pofd();
    cmd.args(["up", "--preset", "cartpole-sparse", "--actors"])
        .arg(actors.to_string())
        .args(["--run", run])
        .args(ON_FREE_PORTS);
    cmd
}

/// Runs pofd to completion; panics with its stderr when it fails.
pub fn pofd_ok(args: &[&str]) -> std::process::Output {
    let out = pofd().args(args).output().expect("pofd runs");
    assert!(
        out.status.success(),
        "pofd {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The mean dense return of a checkpoint's deterministic policy over 100 episodes.
pub fn eval_mean(ckpt: &Path) -> f64 {
    let out = pofd_ok(&[
        "eval",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--episodes",
        "100",
        "--json",
    ]);
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    e["mean_return"].as_f64().unwrap()
}

/// The mean dense return a lag-1 `pofd up` run of cartpole-sparse reaches at least, with its
/// best.ckpt or its final.ckpt (an untrained policy: about 20). Runs with lag 1 are not
/// reproducible and learn worse on a loaded host: one CI run ended with best 375.6 and final
/// 462.6, one (the whole suite beside two Humanoid trainings) with 382.0 and 381.4, where
/// eleven others (the README's eight, three more beside those trainings) reached 500 with one
/// of the two, so the bar says "learned" with room below the lowest.
pub const LEARNED: f64 = 250.0;

/// Asserts that a `pofd up` run directory holds a policy with a mean dense return of at
/// least [`LEARNED`]: its best.ckpt (by recent training return at checkpoints) or its
/// final.ckpt. best.ckpt is chosen by stochastic training returns, so it is not always the
/// better of the two, and the run has learned when either has.
pub fn assert_a_policy_learned(dir: &Path, run: &str) {
    let best = eval_mean(&dir.join("best.ckpt"));
    let last = eval_mean(&dir.join("final.ckpt"));
    println!("{run}: best {best}, final {last}");
    assert!(
        best.max(last) >= LEARNED,
        "mean dense return: best.ckpt {best}, final {last}"
    );
}

/// A child process killed (and reaped) when the test ends, passed or failed.
pub struct Reaped(pub std::process::Child);

impl std::ops::Deref for Reaped {
    type Target = std::process::Child;
    fn deref(&self) -> &std::process::Child {
        &self.0
    }
}

impl std::ops::DerefMut for Reaped {
    fn deref_mut(&mut self) -> &mut std::process::Child {
        &mut self.0
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Direct children of `pid` with their command lines.
pub fn children(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return out;
    };
    for task in tasks.flatten() {
        let Ok(list) = std::fs::read_to_string(task.path().join("children")) else {
            continue;
        };
        for child in list
            .split_whitespace()
            .filter_map(|c| c.parse::<u32>().ok())
        {
            let cmdline = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
            let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            out.push((child, cmdline));
        }
    }
    out
}

/// The child of `pid` whose command line contains every one of `words`.
pub fn child_with(pid: u32, words: &[&str]) -> Option<u32> {
    children(pid)
        .into_iter()
        .find(|(_, cmd)| words.iter().all(|w| cmd.contains(w)))
        .map(|(p, _)| p)
}

pub fn alive(pid: u32) -> bool {
    // A zombie has exited: only its parent's wait is missing.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            !s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
        .unwrap_or(false)
}

pub fn kill(pid: u32, signal: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .expect("kill runs")
        .success();
    assert!(ok, "kill -{signal} {pid}");
}

/// Polls `f` every 20 ms until it gives a value or `timeout` passes.
pub fn wait_for<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The metrics rows written so far.
pub fn metrics(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The newest iteration in the metrics.
pub fn last_iteration(dir: &Path) -> u64 {
    metrics(dir)
        .last()
        .and_then(|m| m["iteration"].as_u64())
        .unwrap_or(0)
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pofd-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The shared-memory services of `run` that still exist.
pub fn services_of(run: &str) -> Vec<String> {
    pofd_transport::shm::services_of(run).expect("iceoryx2 service list")
}

/// Starts `pofd demo-store` on 127.0.0.1:0 with extra flags; returns it and its URL (read
/// from the line it prints when listening: https:// with --tls).
pub fn spawn_store(data: &std::path::Path, extra: &[&str]) -> (std::process::Child, String) {
    let mut child = pofd()
        .args([
            "demo-store",
            "--listen",
            "127.0.0.1:0",
            "--data",
            data.to_str().unwrap(),
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("pofd demo-store starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://") || w.starts_with("https://"))
        .unwrap_or_else(|| panic!("no URL in {line:?}"))
        .trim_end_matches(',')
        .to_string();
    (child, url)
}

/// The lines a child writes to `stream` (a progress line's `\r` parts each a line),
/// collected on a thread for the assertions after it has ended.
pub fn collect_lines(
    stream: impl std::io::Read + Send + 'static,
) -> (
    std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    std::thread::JoinHandle<()>,
) {
    let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = log.clone();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stream).split(b'\n').flatten() {
            let text = String::from_utf8_lossy(&line).into_owned();
            sink.lock()
                .unwrap()
                .extend(text.split('\r').map(String::from));
        }
    });
    (log, reader)
}

/// Writes a bearer token file as a user should: readable by its owner only.
pub fn write_token(path: &Path, token: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, format!("{token}\n")).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
}
