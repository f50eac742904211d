//! `--video-every K`: a short clip of the current policy every K iterations, written into the
//! run directory (DIR/videos/iter-NNNNNN.gif), drawn on a thread of its own at the lowest
//! priority so the learner never waits for it: an iteration whose clip would start while the
//! last is still being drawn gets none, and the run says how many it skipped.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::thread::JoinHandle;

use pofd_core::policy::weights::PolicyWeights;
use pofd_render::{Camera, ClipOptions};

use crate::error::{Error, Result, Within};

/// Frames of the clips: half gymnasium's size, so a clip costs a few seconds.
const CLIP_SCALE: u32 = 2;

/// One episode at half gymnasium's size, on evaluation seeds.
fn clip_options(env: &str) -> ClipOptions {
    let (width, height) = pofd_render::default_size(env);
    ClipOptions {
        episodes: 1,
        width: width / CLIP_SCALE,
        height: height / CLIP_SCALE,
        camera: Camera::Default,
        seed: 1_000_000,
        max_fps: 50.0,
    }
}

/// The clips' thread, and what the learner hands it.
pub struct Videographer {
    every: usize,
    videos: PathBuf,
    clips: SyncSender<(usize, PolicyWeights)>,
    thread: JoinHandle<Result<usize>>,
    skipped: usize,
}

/// Clips written, and skipped because the one before was still being drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Filmed {
    pub written: usize,
    pub skipped: usize,
}

impl Videographer {
    /// Fails when `env` cannot be drawn here (no offscreen GL context, for MuJoCo envs), or
    /// `every` is 0: before training, not at the first clip.
    pub fn check(env: &str, every: usize) -> Result<()> {
        if every == 0 {
            return Err(Error::Invalid("--video-every must be at least 1".into()));
        }
        let options = clip_options(env);
        // Made and dropped here only to fail when rendering cannot work.
        pofd_render::Renderer::new(env, options.width, options.height, &options.camera)
            .within(|| "--video-every".to_string())?;
        Ok(())
    }

    /// [`Videographer::check`]s, then starts the thread that writes the clips into
    /// `dir/videos`.
    pub fn start(env: &str, dir: &Path, every: usize) -> Result<Videographer> {
        Videographer::check(env, every)?;
        let options = clip_options(env);
        let videos = dir.join("videos");
        std::fs::create_dir_all(&videos)
            .within(|| format!("cannot create {}", videos.display()))?;
        let (clips, requests) = mpsc::sync_channel::<(usize, PolicyWeights)>(0);
        let (env, into) = (env.to_string(), videos.clone());
        let thread = std::thread::spawn(move || {
            pofd_render::yield_to_others();
            let mut written = 0;
            for (iteration, weights) in requests {
                let clip = pofd_render::policy_clip(&weights, &env, &options)
                    .within(|| format!("the clip of iteration {iteration}"))?;
                let path: PathBuf = into.join(format!("iter-{iteration:06}.gif"));
                pofd_render::write_video(&path, &clip.frames, clip.fps)
                    .within(|| format!("the clip of iteration {iteration}"))?;
                written += 1;
            }
            Ok(written)
        });
        Ok(Videographer {
            every,
            videos,
            clips,
            thread,
            skipped: 0,
        })
    }

    /// Hands the policy of `iteration` over when a clip is due and the thread is free.
    pub fn offer(&mut self, iteration: usize, weights: &PolicyWeights) {
        if !iteration.is_multiple_of(self.every) {
            return;
        }
        match self.clips.try_send((iteration, weights.clone())) {
            Ok(()) => {}
            // The thread is drawing the last clip; or it stopped, and finish says why.
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.skipped += 1,
        }
    }

    /// Waits for the clip being drawn, then stops the thread; says what it filmed unless
    /// `quiet`.
    pub fn finish(self, quiet: bool) -> Result<Filmed> {
        drop(self.clips);
        let written = self
            .thread
            .join()
            .map_err(|_| Error::Invalid("the video thread panicked".into()))??;
        if !quiet {
            eprintln!(
                "videos: {written} clips in {} ({} skipped: the clip before was still being \
                 drawn)",
                self.videos.display(),
                self.skipped
            );
        }
        Ok(Filmed {
            written,
            skipped: self.skipped,
        })
    }
}
