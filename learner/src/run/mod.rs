//! A run's lifecycle, once for every way of training: the run directory with its lock,
//! config.toml, metrics.jsonl and checkpoints; which checkpoint a run resumes or branches
//! from; the checkpoint cadence; best and final policies. `pofd train` hands [`Run::train`]
//! in-process channels and `pofd learner` shared memory and gRPC; nothing else differs.
//!
//! Files of a run directory: `config.toml` (the resolved configuration), `metrics.jsonl`
//! (one [`IterationMetrics`] row per iteration), `events.out.tfevents.*` (the same numbers
//! for TensorBoard, [`events`]), `latest.ckpt` (every
//! [`Cadence::every`] iterations and at the end; what a resumed run continues from),
//! `best.ckpt`, `final.ckpt` (when the run is over), `run-id` (a distributed run's id),
//! `run.lock`, and `iter-NNNNNN.ckpt` when `checkpoint_every` is set and no store keeps the
//! numbered checkpoints.

mod best;
mod dir;
pub mod events;
mod progress;
mod resume;

use std::path::Path;

use pofd_core::demo::Demonstration;
use pofd_core::policy::weights::PolicyWeights;

pub use best::Best;
pub use dir::{RunDir, check_owner, owner};
pub use events::EventFile;
pub use progress::{Progress, STOP_WINDOW, fmt_return};

use crate::checkpoint::Checkpoint;
use crate::runner::{Gatherer, Hooks, Intake};
use crate::{Error, Learner, TrainConfig};
use pofd_core::link::{ChunkRx, WeightsTx};

/// The metrics file of a run directory.
pub const METRICS: &str = "metrics.jsonl";

/// Checkpoints every this many iterations when the config's `checkpoint_every` is 0.
pub const DEFAULT_CHECKPOINT_EVERY: usize = 10;

/// Where numbered checkpoints go besides the run directory (the demo store of `pofd up`).
pub trait CheckpointStore {
    /// The versions of the run's checkpoints there, newest first.
    fn versions(&mut self) -> Result<Vec<u64>, Error>;
    /// The checkpoint of `version`, read and checked.
    fn get(&mut self, version: u64) -> Result<Checkpoint, Error>;
    /// Keeps `ckpt` under its policy version.
    fn put(&mut self, ckpt: &Checkpoint) -> Result<(), Error>;
}

/// Which checkpoint a run starts from.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// A new run, or a branch of another run's checkpoint (its policy, optimiser,
    /// discriminator and env steps under this run's configuration). A directory that holds
    /// a run already is refused unless `overwrite`: its files would be replaced.
    New {
        from: Option<&'a Path>,
        overwrite: bool,
    },
    /// Carries on the run the directory (or the store) holds when there is one, else as
    /// `New`. `budget_may_change`: the run may be carried on to another `steps` (and
    /// `checkpoint_every`); otherwise its configuration must be the same.
    Resume {
        from: Option<&'a Path>,
        budget_may_change: bool,
    },
}

/// How a run is told to behave, besides its configuration.
pub struct RunOptions<'a> {
    pub start: Start<'a>,
    /// A distributed run's id: the directory becomes that run's (`DIR/run-id`).
    pub run_id: Option<&'a str>,
    /// `pofd expert`: stop as soon as the mean return of the last [`STOP_WINDOW`] episodes
    /// reaches it; final.ckpt is then the policy that collected them.
    pub stop_at_return: Option<f64>,
    /// No progress lines.
    pub quiet: bool,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ended {
    /// The mean return reached the stop return: final.ckpt is the policy that had it.
    StopReturn,
    /// Every env step of the budget was used.
    Budget {
        env_steps: u64,
        /// The mean return of the last iteration's window of episodes.
        last_return: Option<f64>,
    },
    /// Stopped from outside before the end; latest.ckpt holds where it stood.
    Interrupted { iteration: usize, env_steps: u64 },
}

/// What [`Run::train`] reports: how it ended and what happened to the chunks.
#[derive(Debug, Clone)]
pub struct Finished {
    pub ended: Ended,
    pub intake: Intake,
    pub last_refusal: Option<String>,
}

/// A run, opened: its directory held, its learner new, resumed or branched.
pub struct Run {
    dir: RunDir,
    learner: Learner,
    progress: Progress,
    best: Best,
    checkpoint_every: usize,
    /// The iteration it started at (a run resumed at its end trains nothing).
    started_at: usize,
}

impl Run {
    /// Opens `dir` for `config` on `demos` (already read and checked against its env).
    /// Everything that could refuse the run is checked before anything is written, so a
    /// refused run leaves the directory as it was.
    pub fn open(
        config: &TrainConfig,
        demos: Option<&Demonstration>,
        dir: &Path,
        options: &RunOptions,
        store: Option<&mut dyn CheckpointStore>,
    ) -> Result<Run, Error> {
        let params = config.clone().check()?;
        let dir = RunDir::lock(dir)?;
        if let Some(run) = options.run_id {
            check_owner(dir.path(), run)?;
        }
        let (resumed, from) = match options.start {
            Start::New { from, overwrite } => {
                if !overwrite && let Some(file) = held_run(&dir) {
                    return Err(Error::Refused(format!(
                        "{} holds a run already (its {file}): --resume carries it on, \
                         --overwrite replaces it, or train into another --out",
                        dir.path().display()
                    )));
                }
                (None, from)
            }
            Start::Resume {
                from,
                budget_may_change,
            } => {
                let same_run = |ckpt: &Checkpoint| {
                    refuse_another_run(ckpt, config, demos, budget_may_change, &dir, options)
                };
                let resumed = resume::newest_usable(&dir, store, &params, demos, &same_run)?;
                if let (None, Some(file), false) = (&resumed, held_run(&dir), options.quiet) {
                    eprintln!(
                        "{} has no checkpoint to resume: a new run replaces its {file}",
                        dir.path().display()
                    );
                }
                (resumed, from)
            }
        };
        let branched = match (&resumed, from) {
            (None, Some(path)) => {
                let ckpt = Checkpoint::load(path)?;
                if params.is_spent(ckpt.meta.env_steps) {
                    return Err(Error::Refused(format!(
                        "{} is at {} env steps already; --steps (the total, {}) leaves no \
                         iteration of {} after that",
                        path.display(),
                        ckpt.meta.env_steps,
                        config.steps,
                        params.batch
                    )));
                }
                Some((ckpt, path))
            }
            _ => None,
        };
        if let Some(run) = options.run_id {
            dir.claim(run)?;
        }
        let text = toml::to_string(config).map_err(|e| Error::Config(e.to_string()))?;
        dir.write("config.toml", text.as_bytes())?;
        // A distributed run's lines come from the learner process among its siblings'.
        let who = if options.run_id.is_some() {
            "learner: "
        } else {
            ""
        };
        let say = |what: &str, l: &Learner| {
            if !options.quiet {
                eprintln!(
                    "{who}{what} at iteration {}, {} env steps",
                    l.iteration(),
                    l.env_steps()
                );
            }
        };
        let was_resumed = resumed.is_some();
        let learner = match (resumed, &branched) {
            (Some(l), _) => {
                dir.truncate_metrics(l.iteration())?;
                say(&format!("resumed {}", where_from(&dir, options)), &l);
                l
            }
            (None, Some((ckpt, path))) => {
                let l = Learner::resume(params, ckpt, demos).map_err(|e| Error::Checkpoint {
                    path: path.display().to_string(),
                    reason: format!("cannot start from it: {e}"),
                })?;
                say(&format!("starting from {}", path.display()), &l);
                l
            }
            (None, None) => Learner::new(params, demos)?,
        };
        if let (Some(r), false) = (learner.pretraining(), options.quiet) {
            eprintln!(
                "behavioural cloning: {} epochs, -log pi(a|s) {:.3} -> {:.3}",
                r.epochs, r.first_nll, r.last_nll
            );
        }
        if let (Some(p), false) = (learner.pretrained(), options.quiet) {
            eprintln!(
                "DQfD pre-training on the demonstration: {} gradient steps, loss {:.3}, \
                 margin loss {:.3}, |TD| {:.3}",
                p.updates, p.loss, p.margin_loss, p.td_error
            );
        }
        let progress = Progress::new(
            &dir.join(METRICS),
            config.steps,
            options.quiet,
            options.stop_at_return,
            learner.env_steps(),
            was_resumed,
            EventFile::open(dir.path(), was_resumed.then(|| learner.env_steps()))?,
        )?;
        let best = if was_resumed {
            Best::open(dir.path())
        } else {
            Best::fresh(dir.path())?
        };
        Ok(Run {
            started_at: learner.iteration(),
            checkpoint_every: config.checkpoint_every,
            dir,
            learner,
            progress,
            best,
        })
    }

    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Trains until the budget is spent, the stop return is reached or `stop()`: chunks
    /// from `chunks`, weights out through `weights`, `observe` told of every update (the
    /// live policy of the PolicyService), checkpoints at the cadence to the directory and
    /// `store`. final.ckpt is written when the run is over (not when interrupted).
    pub fn train(
        mut self,
        gatherer: &mut Gatherer,
        chunks: &mut dyn ChunkRx,
        weights: &mut dyn WeightsTx,
        observe: &mut dyn FnMut(&Learner, &PolicyWeights),
        mut store: Option<&mut dyn CheckpointStore>,
        stop: &dyn Fn() -> bool,
    ) -> Result<Finished, Error> {
        let every = match self.checkpoint_every {
            0 => DEFAULT_CHECKPOINT_EVERY,
            k => k,
        };
        let numbered_here = self.checkpoint_every > 0 && store.is_none();
        let (progress, best, dir) = (&mut self.progress, &mut self.best, &self.dir);
        progress.acting(&self.learner)?;
        let reached = std::cell::Cell::new(false);
        let intake = crate::runner::run(
            &mut self.learner,
            gatherer,
            chunks,
            weights,
            Hooks {
                on_iteration: &mut |learner, m, published| {
                    observe(learner, published);
                    // The row first: a checkpoint of iteration k is resumed with the rows up
                    // to k kept, so row k must be on disk before the checkpoint is.
                    progress.record(learner, m)?;
                    reached.set(progress.reached());
                    if m.iteration.is_multiple_of(every) {
                        let ckpt = learner.checkpoint()?;
                        keep(&ckpt, dir, best, store.as_deref_mut())?;
                        if numbered_here {
                            ckpt.save(&dir.join(&format!("iter-{:06}.ckpt", m.iteration)))?;
                        }
                    }
                    Ok(())
                },
                stop: &|| reached.get() || stop(),
            },
        )?;
        let learner = &self.learner;
        // A run resumed at its end trained nothing, and its checkpoint stands: another of the
        // same version would differ in what a resume does not restore, and a store refuses it.
        if learner.iteration() != self.started_at {
            keep(&learner.checkpoint()?, dir, best, store)?;
        }
        let reached = self.progress.reached();
        let ended = if reached {
            Ended::StopReturn
        } else if learner.is_done() {
            Ended::Budget {
                env_steps: learner.env_steps(),
                last_return: self.progress.last_return,
            }
        } else {
            return Ok(Finished {
                ended: Ended::Interrupted {
                    iteration: learner.iteration(),
                    env_steps: learner.env_steps(),
                },
                intake,
                last_refusal: gatherer.last_refusal.clone(),
            });
        };
        self.progress
            .finish(learner, &self.dir.join("final.ckpt"))?;
        Ok(Finished {
            ended,
            intake,
            last_refusal: gatherer.last_refusal.clone(),
        })
    }
}

/// The cadence's checkpoint: latest.ckpt, the store, and an offer to best.ckpt.
fn keep<'s>(
    ckpt: &Checkpoint,
    dir: &RunDir,
    best: &mut Best,
    store: Option<&mut (dyn CheckpointStore + 's)>,
) -> Result<(), Error> {
    ckpt.save(&dir.join("latest.ckpt"))?;
    if let Some(store) = store {
        store.put(ckpt)?;
    }
    best.offer(ckpt)
}

/// The file that shows a run was trained in `dir`, if one does.
fn held_run(dir: &RunDir) -> Option<&'static str> {
    [METRICS, "latest.ckpt", "final.ckpt"]
        .into_iter()
        .find(|f| std::fs::metadata(dir.join(f)).is_ok_and(|m| m.len() > 0))
}

fn where_from(dir: &RunDir, options: &RunOptions) -> String {
    match options.run_id {
        Some(run) => format!("run {run}"),
        None => dir.join("latest.ckpt").display().to_string(),
    }
}

/// A checkpoint of another run (other settings, another demonstration) is not carried on.
fn refuse_another_run(
    ckpt: &Checkpoint,
    config: &TrainConfig,
    demos: Option<&Demonstration>,
    budget_may_change: bool,
    dir: &RunDir,
    options: &RunOptions,
) -> Result<(), Error> {
    let difference = if budget_may_change {
        ckpt.meta.differs_beyond_budget(config, demos)
    } else {
        ckpt.meta.differs_from(config, demos)
    };
    let Some(difference) = difference else {
        return Ok(());
    };
    Err(Error::Refused(match (options.run_id, budget_may_change) {
        (Some(run), true) => format!(
            "run {run} (iteration {}) was trained with {difference} than this learner's; a \
             resumed run may change only --steps and --checkpoint-every: give another --run \
             and --out to start a new one",
            ckpt.meta.iteration
        ),
        _ => format!(
            "{} was trained with {difference} than this run's; remove it to start over",
            dir.join("latest.ckpt").display()
        ),
    }))
}
