//! `--video-every K`: a short clip of the current policy every K iterations, written into the
//! run directory (DIR/videos/iter-NNNNNN.gif), drawn on a thread of its own so the learner
//! never waits for it: an iteration whose clip would start while the last is still being
//! drawn gets none, and the run says how many it skipped.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::thread::JoinHandle;

use pofd_core::policy::weights::PolicyWeights;
use pofd_render::{Camera, ClipOptions};

use crate::error::{Error, Result, Within};

/// Frames of the clips: half gymnasium's size, so a clip costs a few seconds.
const CLIP_SCALE: u32 = 2;

/// The clips' thread, and what the learner hands it.
pub struct Videographer {
    every: usize,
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
    /// Checks that `env` can be drawn here (an offscreen GL context, for MuJoCo envs), then
    /// starts the thread that writes the clips into `dir/videos`.
    pub fn start(env: &str, dir: &Path, every: usize) -> Result<Videographer> {
        if every == 0 {
            return Err(Error::Invalid("--video-every must be at least 1".into()));
        }
        let (width, height) = pofd_render::default_size(env);
        let options = ClipOptions {
            episodes: 1,
            width: width / CLIP_SCALE,
            height: height / CLIP_SCALE,
            camera: Camera::Default,
            seed: 1_000_000,
            max_fps: 50.0,
        };
        // Made and dropped here only to fail before training when rendering cannot work.
        pofd_render::Renderer::new(env, options.width, options.height, &options.camera)
            .within(|| "--video-every".to_string())?;
        let videos = dir.join("videos");
        std::fs::create_dir_all(&videos)
            .within(|| format!("cannot create {}", videos.display()))?;
        let (clips, requests) = mpsc::sync_channel::<(usize, PolicyWeights)>(0);
        let env = env.to_string();
        let thread = std::thread::spawn(move || {
            let mut written = 0;
            for (iteration, weights) in requests {
                let clip = pofd_render::policy_clip(&weights, &env, &options)
                    .within(|| format!("the clip of iteration {iteration}"))?;
                let path: PathBuf = videos.join(format!("iter-{iteration:06}.gif"));
                pofd_render::write_video(&path, &clip.frames, clip.fps)
                    .within(|| format!("the clip of iteration {iteration}"))?;
                written += 1;
            }
            Ok(written)
        });
        Ok(Videographer {
            every,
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

    /// Waits for the clip being drawn, then stops the thread.
    pub fn finish(self) -> Result<Filmed> {
        drop(self.clips);
        let written = self
            .thread
            .join()
            .map_err(|_| Error::Invalid("the video thread panicked".into()))??;
        Ok(Filmed {
            written,
            skipped: self.skipped,
        })
    }
}
