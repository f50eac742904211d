//! How far a long task is, as a person reads it: done of total, the pace, when it ends.
//!
//! [`Pace`] estimates the time left from the recent pace rather than the whole run's: an
//! off-policy run acts at random for its first steps (fast), then learns (slow), and its
//! overall mean would promise an end far too soon. [`Ticker`] prints a progress line for
//! commands that count units (episodes evaluated, runs of a reproduction): rewritten in
//! place on a terminal, a line every [`LINE_EVERY`] otherwise, nothing when quiet.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Seconds as a progress line prints them: `42s`, `3m05s`, `2h07m`.
pub fn fmt_duration(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "-".into();
    }
    let s = seconds.round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s % 3600 / 60),
    }
}

/// The recent rate of a count that grows: over the last quarter of the elapsed time (at
/// least [`Pace::MIN_WINDOW`]), so a change of pace shows within a quarter of the run.
#[derive(Debug, Clone)]
pub struct Pace {
    samples: VecDeque<(Instant, u64)>,
    started: Instant,
}

impl Pace {
    pub const MIN_WINDOW: Duration = Duration::from_secs(10);

    /// A count that stands at `done` now.
    pub fn new(done: u64) -> Pace {
        Pace::starting_at(Instant::now(), done)
    }

    fn starting_at(at: Instant, done: u64) -> Pace {
        Pace {
            samples: VecDeque::from([(at, done)]),
            started: at,
        }
    }

    /// The count stands at `done` now.
    pub fn note(&mut self, done: u64) {
        self.note_at(Instant::now(), done);
    }

    fn note_at(&mut self, at: Instant, done: u64) {
        self.samples.push_back((at, done));
        let window = (at - self.started).div_f64(4.0).max(Self::MIN_WINDOW);
        // Keep one sample at or before the window's start, so the rate spans the window.
        while self.samples.len() > 2 && at - self.samples[1].0 >= window {
            self.samples.pop_front();
        }
    }

    /// Units per second over the window; `None` before two samples apart in time.
    pub fn rate(&self) -> Option<f64> {
        let (&(t0, d0), &(t1, d1)) = (self.samples.front()?, self.samples.back()?);
        let dt = (t1 - t0).as_secs_f64();
        (dt > 0.0 && d1 >= d0).then(|| (d1 - d0) as f64 / dt)
    }

    /// Seconds until the count reaches `total` at the recent rate (infinite when unknown).
    pub fn seconds_left(&self, total: u64) -> f64 {
        let done = self.samples.back().map_or(0, |s| s.1);
        match self.rate() {
            Some(r) if r > 0.0 => total.saturating_sub(done) as f64 / r,
            _ if done >= total => 0.0,
            _ => f64::INFINITY,
        }
    }
}

/// How often a progress line is printed when stderr is not a terminal.
pub const LINE_EVERY: Duration = Duration::from_secs(30);

/// A progress line for a task of `total` units.
pub struct Ticker {
    what: String,
    unit: &'static str,
    total: u64,
    done: u64,
    pace: Pace,
    out: Out,
    shown: Instant,
}

enum Out {
    Quiet,
    /// Rewritten in place, at most a few times a second.
    Terminal,
    /// A line every [`LINE_EVERY`], for logs.
    Lines,
}

impl Ticker {
    /// `what` names the task (`eval Hopper-v4`), `unit` what is counted (`episodes`).
    pub fn new(what: impl Into<String>, unit: &'static str, total: u64, quiet: bool) -> Ticker {
        let out = match (quiet, std::io::stderr().is_terminal()) {
            (true, _) => Out::Quiet,
            (false, true) => Out::Terminal,
            (false, false) => Out::Lines,
        };
        Ticker {
            what: what.into(),
            unit,
            total,
            done: 0,
            pace: Pace::new(0),
            out,
            shown: Instant::now(),
        }
    }

    /// `by` more units are done; prints the line when one is due.
    pub fn advance(&mut self, by: u64) {
        self.done += by;
        self.pace.note(self.done);
        let due = match self.out {
            Out::Quiet => false,
            Out::Terminal => self.shown.elapsed() >= Duration::from_millis(250),
            Out::Lines => self.shown.elapsed() >= LINE_EVERY,
        };
        if due {
            self.shown = Instant::now();
            self.show();
        }
    }

    /// The line as it stands: `eval Hopper-v4: [ 42.0%] 210/500 episodes  ETA 1m05s`.
    pub fn line(&self) -> String {
        format!(
            "{}: [{:>5.1}%] {}/{} {}  ETA {}",
            self.what,
            100.0 * self.done as f64 / self.total.max(1) as f64,
            self.done,
            self.total,
            self.unit,
            fmt_duration(self.pace.seconds_left(self.total))
        )
    }

    fn show(&self) {
        let mut err = std::io::stderr().lock();
        // A closed stderr is no reason to stop the task.
        let _ = match self.out {
            Out::Quiet => Ok(()),
            Out::Terminal => write!(err, "\r{}   ", self.line()),
            Out::Lines => writeln!(err, "{}", self.line()),
        };
    }
}

impl Drop for Ticker {
    /// Ends the line on a terminal (done or failed), so what is printed next starts on its
    /// own.
    fn drop(&mut self) {
        if let Out::Terminal = self.out {
            self.show();
            eprintln!();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_says_them() {
        assert_eq!(fmt_duration(41.6), "42s");
        assert_eq!(fmt_duration(185.0), "3m05s");
        assert_eq!(fmt_duration(7620.0), "2h07m");
        assert_eq!(fmt_duration(f64::INFINITY), "-");
    }

    #[test]
    fn the_pace_follows_a_slowdown_where_the_overall_mean_would_not() {
        // 100 s at 1,000 units/s (warm-up), then 300 s at 100 units/s.
        let t0 = Instant::now();
        let mut pace = Pace::starting_at(t0, 0);
        for s in 1..=400u64 {
            let done = if s <= 100 {
                1000 * s
            } else {
                100_000 + 100 * (s - 100)
            };
            pace.note_at(t0 + Duration::from_secs(s), done);
        }
        let rate = pace.rate().unwrap();
        assert!((rate - 100.0).abs() < 1e-9, "recent rate {rate}");
        // 130,000 done of 200,000: 700 s left at 100/s; the overall mean (325/s) says 215 s.
        assert!((pace.seconds_left(200_000) - 700.0).abs() < 1e-6);
        assert_eq!(pace.seconds_left(100), 0.0);
    }

    #[test]
    fn an_unknown_pace_has_no_end() {
        let pace = Pace::new(0);
        assert_eq!(pace.rate(), None);
        assert!(pace.seconds_left(10).is_infinite());
        let ticker = Ticker::new("eval CartPole-v1", "episodes", 500, true);
        assert_eq!(
            ticker.line(),
            "eval CartPole-v1: [  0.0%] 0/500 episodes  ETA -"
        );
    }
}
