//! The supervisor of `pofd up`'s children: each is started, restarted with exponential
//! backoff when it crashes (but not forever when it fails right after starting), and
//! stopped with SIGTERM, then SIGKILL after a grace period.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::error::{Result, Within, ensure};

/// A supervised child: how to start it, and its restarts.
pub struct Supervised {
    name: String,
    program: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    started: Instant,
    restarts: u32,
    /// Failures in a row within `QUICK_FAILURE` of starting: a child that cannot start
    /// (bad config, missing library) is not restarted forever.
    quick_failures: u32,
    next_start: Instant,
    /// Its successful exit ends the run (the learner).
    finishes_run: bool,
}

const QUICK_FAILURE: Duration = Duration::from_secs(5);
const MAX_QUICK_FAILURES: u32 = 5;

impl Supervised {
    /// `program args`, called `name` in what the supervisor says.
    pub fn new(name: String, program: PathBuf, args: Vec<String>) -> Supervised {
        Supervised {
            name,
            program,
            args,
            child: None,
            started: Instant::now(),
            restarts: 0,
            quick_failures: 0,
            next_start: Instant::now(),
            finishes_run: false,
        }
    }

    /// Its successful exit ends the run.
    pub fn finishing_the_run(mut self) -> Supervised {
        self.finishes_run = true;
        self
    }
}

impl Supervised {
    /// Starts it (its output is dropped unless it finishes the run; with `quiet`, its
    /// errors too).
    pub fn start(&mut self, quiet: bool) -> Result<()> {
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args).stdin(Stdio::null());
        if !self.finishes_run {
            cmd.stdout(Stdio::null());
        }
        // The learner is given --quiet itself and then says only why it failed, which
        // `pofd up` points to; the other children's lines are dropped.
        if quiet && !self.finishes_run {
            cmd.stderr(Stdio::null());
        }
        self.child = Some(
            cmd.spawn()
                .within(|| format!("cannot start {}", self.name))?,
        );
        self.started = Instant::now();
        Ok(())
    }

    /// Stops it: SIGTERM, then SIGKILL if it is still there after 10 s.
    pub fn terminate(&mut self) {
        if let Some(child) = &mut self.child {
            // SIGTERM first (graceful), then SIGKILL after a grace period.
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    self.child = None;
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
            self.child = None;
        }
    }
}

/// Why [`supervise`] returned.
pub enum Outcome {
    Finished,
    Interrupted,
}

/// Starts every child, restarts crashed ones with exponential backoff (0.5 s doubling to
/// 10 s), and returns when the learner has finished or on Ctrl-C / SIGTERM.
pub fn supervise(children: &mut [Supervised], stop: &AtomicBool, quiet: bool) -> Result<Outcome> {
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Outcome::Interrupted);
        }
        for c in children.iter_mut() {
            if c.child.is_none() {
                if Instant::now() >= c.next_start {
                    c.start(quiet)?;
                }
                continue;
            }
            let status = c.child.as_mut().expect("running").try_wait()?;
            let Some(status) = status else { continue };
            c.child = None;
            if c.finishes_run && status.success() {
                return Ok(Outcome::Finished);
            }
            if c.started.elapsed() < QUICK_FAILURE {
                c.quick_failures += 1;
                ensure(c.quick_failures < MAX_QUICK_FAILURES, || {
                    format!(
                        "{} failed {MAX_QUICK_FAILURES} times in a row right after starting \
                         ({status}); its error is above",
                        c.name
                    )
                })?;
            } else {
                c.quick_failures = 0;
            }
            c.restarts += 1;
            let backoff =
                Duration::from_millis(500 * (1 << c.restarts.min(5))).min(Duration::from_secs(10));
            c.next_start = Instant::now() + backoff;
            eprintln!(
                "pofd up: {} exited ({status}); restart {} in {:.1} s",
                c.name,
                c.restarts,
                backoff.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
