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
    /// Crashes since the child last ran a healthy while: how long the next restart waits.
    backoff_level: u32,
    /// Failures in a row within `QUICK_FAILURE` of starting: a child that cannot start
    /// (bad config, missing library) is not restarted forever.
    quick_failures: u32,
    next_start: Instant,
    /// Its successful exit ends the run (the learner).
    finishes_run: bool,
}

const QUICK_FAILURE: Duration = Duration::from_secs(5);
/// A child that ran this long before it exited was healthy: its backoff starts again.
const HEALTHY: Duration = Duration::from_secs(60);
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
            backoff_level: 0,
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

/// The wait before a restart after `level` crashes in a row: 1 s doubling to 10 s.
fn backoff(level: u32) -> Duration {
    Duration::from_millis(500 * (1 << level.min(5))).min(Duration::from_secs(10))
}

/// The backoff level after a crash of a child that had run for `ran`: one more, or afresh
/// for a child that ran a healthy while (a crash an hour in is not the sixth of a series).
fn level_after(level: u32, ran: Duration) -> u32 {
    if ran >= HEALTHY { 1 } else { level + 1 }
}

/// Why [`supervise`] returned.
pub enum Outcome {
    Finished,
    Interrupted,
}

/// Starts every child, restarts crashed ones with exponential backoff (`backoff`; afresh
/// for a child that ran a healthy while), and returns when the learner has finished or on
/// Ctrl-C / SIGTERM.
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
            c.backoff_level = level_after(c.backoff_level, c.started.elapsed());
            let backoff = backoff(c.backoff_level);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backoff_starts_afresh_after_a_healthy_while() {
        let crashed_quickly = (0..6).fold(0, |l, _| level_after(l, Duration::from_secs(2)));
        assert_eq!(backoff(crashed_quickly), Duration::from_secs(10));
        let after_a_while = level_after(crashed_quickly, HEALTHY);
        assert_eq!(backoff(after_a_while), Duration::from_secs(1));
        assert_eq!(
            level_after(after_a_while, HEALTHY - Duration::from_secs(1)),
            2
        );
    }

    #[test]
    fn the_backoff_doubles_to_ten_seconds() {
        let waits: Vec<u64> = (1..=6).map(|l| backoff(l).as_millis() as u64).collect();
        assert_eq!(waits, [1000, 2000, 4000, 8000, 10000, 10000]);
    }
}
