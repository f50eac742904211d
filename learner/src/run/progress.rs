//! What a run reports as it goes: a row per iteration in `DIR/metrics.jsonl` (with the
//! wall-clock rate) and the same numbers in its TensorBoard event file, the progress line on
//! stderr, and the stop return of `pofd expert`.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

use pofd_core::progress::{Pace, fmt_duration};

use super::events::EventFile;
use crate::checkpoint::Checkpoint;
use crate::{Error, IterationMetrics, Learner};

/// The stop return is reached when the mean of this many latest episodes reaches it. The
/// 100 of metrics' mean return lag a fast learner: CartPole's demonstrator once stopped at a
/// mean of 45 with a policy whose own episodes ran 113 to 500.
pub const STOP_WINDOW: usize = 10;

/// A return as the progress line prints it (`-` when no episode has ended).
pub fn fmt_return(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

pub struct Progress {
    metrics: std::fs::File,
    events: EventFile,
    total: u64,
    quiet: bool,
    tty: bool,
    pub(super) started: Instant,
    last: Instant,
    last_steps: u64,
    /// The recent pace in env steps, for the ETA and the printed rate.
    pace: Pace,
    stop_at_return: Option<f64>,
    reached: bool,
    pub(super) last_return: Option<f64>,
    /// With a stop return: the policy collecting the current iteration's episodes. When
    /// they reach the return, this (not the updated one) is the final checkpoint, the policy
    /// that has the return: PPO's next update can be much better (CartPole: from a mean of
    /// 45 to episodes of 145 to 500).
    acting: Option<Checkpoint>,
}

impl Progress {
    /// `start_steps`: the env steps the run starts from (a resumed or branched one), which its
    /// rates leave out; `append`: a resumed run continues its metrics.jsonl.
    pub fn new(
        metrics_path: &Path,
        total: u64,
        quiet: bool,
        stop_at_return: Option<f64>,
        start_steps: u64,
        append: bool,
        events: EventFile,
    ) -> Result<Progress, Error> {
        let metrics = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(metrics_path)
            .map_err(|e| Error::Io {
                path: metrics_path.display().to_string(),
                what: "cannot open".into(),
                reason: e.to_string(),
            })?;
        Ok(Progress {
            metrics,
            events,
            total,
            quiet,
            tty: std::io::stderr().is_terminal() && !quiet,
            started: Instant::now(),
            last: Instant::now(),
            last_steps: start_steps,
            pace: Pace::new(start_steps),
            stop_at_return,
            reached: false,
            last_return: None,
            acting: None,
        })
    }

    /// Notes `learner`'s policy as the one collecting the next iteration (with a stop return).
    pub fn acting(&mut self, learner: &Learner) -> Result<(), Error> {
        if self.stop_at_return.is_some() && !self.reached {
            self.acting = Some(learner.checkpoint()?);
        }
        Ok(())
    }

    /// Writes the iteration's row (with its wall-clock rate) and the progress line; notes
    /// whether the stop return was reached.
    pub fn record(&mut self, learner: &Learner, m: &IterationMetrics) -> Result<(), Error> {
        let mut m = m.clone();
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        m.steps_per_s = (m.env_steps - self.last_steps) as f64 / dt.max(1e-9);
        m.rollout_s = (dt - m.update_s).max(0.0);
        self.last = now;
        self.last_steps = m.env_steps;
        self.last_return = m.mean_return;
        let row = serde_json::to_string(&m).map_err(|e| Error::hook(&e))?;
        writeln!(self.metrics, "{row}").map_err(|e| Error::Io {
            path: super::METRICS.into(),
            what: "cannot append to".into(),
            reason: e.to_string(),
        })?;
        self.events.record(&m)?;
        self.pace.note(m.env_steps);
        let mut line = format!(
            "[{:>5.1}%] {}/{} steps  {:.0} steps/s  ETA {}  return {}  sparse {}",
            100.0 * m.env_steps as f64 / self.total as f64,
            m.env_steps,
            self.total,
            self.pace.rate().unwrap_or(m.steps_per_s),
            fmt_duration(self.pace.seconds_left(self.total)),
            fmt_return(m.mean_return),
            fmt_return(m.mean_sparse_return)
        );
        if let Some(d) = &m.discriminator {
            line += &format!(
                "  D(policy) {:.2} D(expert) {:.2}",
                d.mean_d_policy, d.mean_d_expert
            );
        }
        if let Some(stop) = self.stop_at_return {
            let returns = learner.recent_returns();
            let window = &returns[returns.len().saturating_sub(STOP_WINDOW)..];
            self.reached = returns.len() >= STOP_WINDOW
                && window.iter().sum::<f64>() / window.len() as f64 >= stop;
        }
        self.acting(learner)?;
        if self.tty {
            eprint!("\r{line}   ");
        } else if !self.quiet
            && (m.iteration.is_multiple_of(10) || learner.is_done() || self.reached)
        {
            eprintln!("{line}");
        }
        Ok(())
    }

    pub fn reached(&self) -> bool {
        self.reached
    }

    /// Writes the final checkpoint: the policy that reached the stop return, else the
    /// learner's.
    pub fn finish(self, learner: &Learner, final_path: &Path) -> Result<(), Error> {
        if self.tty {
            eprintln!();
        }
        match (&self.acting, self.reached) {
            (Some(acting), true) => acting.save(final_path)?,
            _ => learner.checkpoint()?.save(final_path)?,
        }
        if !self.quiet {
            eprintln!(
                "trained {} env steps in {:.1} s; checkpoint {}",
                learner.env_steps(),
                self.started.elapsed().as_secs_f64(),
                final_path.display()
            );
        }
        Ok(())
    }
}
