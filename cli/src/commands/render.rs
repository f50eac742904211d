//! `pofd render`: a video of a checkpoint's policy acting, or of a demonstration replayed
//! (`pofd_render` draws the frames: MuJoCo's renderer offscreen, no display needed).

use std::path::PathBuf;

use anyhow::Context;
use pofd_core::policy::weights::PolicyWeights;
use pofd_learner::checkpoint::Checkpoint;
use pofd_render::{Camera, ClipOptions};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["checkpoint", "demo"])))]
pub struct RenderArgs {
    /// The checkpoint whose policy acts (its most likely action).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// A demonstration to replay instead: a .npz file or builtin:NAME (needs --env).
    #[arg(long, requires = "env")]
    demo: Option<String>,
    /// The env of --demo.
    #[arg(long)]
    env: Option<String>,
    /// Episodes in the video.
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Frame width in pixels (default: gymnasium's, 480 for MuJoCo, 600 for classic control).
    #[arg(long)]
    width: Option<u32>,
    /// Frame height in pixels (default: 480 for MuJoCo, 400 for classic control).
    #[arg(long)]
    height: Option<u32>,
    /// A camera of the model by name, or `free`; default: the model's `track` camera where it
    /// has one.
    #[arg(long)]
    camera: Option<String>,
    /// The video's highest frame rate: steps are skipped evenly above it (GIF players show
    /// at most 50 a second).
    #[arg(long, default_value_t = 50.0)]
    fps: f64,
    /// Seed of the first episode's reset.
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// The video: FILE.gif, or FILE.mp4 (needs ffmpeg).
    #[arg(long)]
    out: PathBuf,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    pofd_render::VideoFormat::of(&args.out)?;
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    if !(args.fps > 0.0 && args.fps <= 100.0) {
        anyhow::bail!("--fps must be above 0 and at most 100");
    }
    let env = match (&args.checkpoint, &args.env) {
        (Some(path), _) => Checkpoint::load(path)?.meta.config.env,
        (None, Some(env)) => env.clone(),
        (None, None) => unreachable!("clap requires --env with --demo"),
    };
    let spec = pofd_core::env::spec(&env)?;
    let (default_width, default_height) = pofd_render::default_size(spec.id);
    let options = ClipOptions {
        episodes: args.episodes,
        width: args.width.unwrap_or(default_width),
        height: args.height.unwrap_or(default_height),
        camera: match args.camera.as_deref() {
            None => Camera::Default,
            Some("free") => Camera::Free,
            Some(name) => Camera::Named(name.to_string()),
        },
        seed: args.seed,
        max_fps: args.fps,
    };
    let clip = match (&args.checkpoint, &args.demo) {
        (Some(path), _) => {
            let ckpt = Checkpoint::load(path)?;
            let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
            pofd_render::policy_clip(&weights, spec.id, &options)?
        }
        (None, Some(source)) => {
            let bytes = match source.strip_prefix("builtin:") {
                Some(name) => pofd_lab::demos::builtin(name)?.to_vec(),
                None => std::fs::read(source)
                    .with_context(|| format!("cannot read demonstration {source}"))?,
            };
            let (demo, _) = pofd_demo_store::npz::import(&bytes, spec, source)
                .with_context(|| format!("demonstration {source}"))?;
            pofd_render::demo_clip(&demo, spec.id, &options)?
        }
        (None, None) => unreachable!("clap requires --checkpoint or --demo"),
    };
    pofd_render::write_video(&args.out, &clip.frames, clip.fps)?;
    if !args.quiet {
        let returns: Vec<String> = clip.returns.iter().map(|r| format!("{r:.1}")).collect();
        eprintln!(
            "wrote {}: {} frames of {}x{} at {:.1} fps, {} episode(s) of {} (steps {:?}, dense \
             return {})",
            args.out.display(),
            clip.frames.len(),
            options.width,
            options.height,
            clip.fps,
            clip.returns.len(),
            spec.id,
            clip.lengths,
            returns.join(", ")
        );
    }
    Ok(())
}
