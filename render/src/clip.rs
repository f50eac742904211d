//! Episodes turned into frames: a policy acting (`pofd render --checkpoint`), or a
//! demonstration replayed (`pofd render --demo`), so a user sees what the agent was shown.

use pofd_actor::envs;
use pofd_core::demo::Demonstration;
use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::{Env, SimState};
use rand::SeedableRng;

use crate::error::{Error, Result};
use crate::{Camera, Frame, Renderer};

/// What a clip shows, and how.
#[derive(Debug, Clone)]
pub struct ClipOptions {
    pub episodes: usize,
    pub width: u32,
    pub height: u32,
    pub camera: Camera,
    /// Seed of the first episode's reset (episode k resets with `seed + k`).
    pub seed: u64,
    /// The video's highest frame rate: steps are skipped evenly above it (GIF players show at
    /// most 50 frames a second).
    pub max_fps: f64,
}

/// Frames of whole episodes, and their dense returns.
#[derive(Debug, Clone)]
pub struct Clip {
    pub frames: Vec<Frame>,
    pub fps: f64,
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
}

/// Every `stride`-th state of an episode becomes a frame, its last state too.
struct Filmer {
    renderer: Renderer,
    stride: usize,
    clip: Clip,
}

impl Filmer {
    fn new(env: &str, options: &ClipOptions) -> Result<Filmer> {
        let renderer = Renderer::new(env, options.width, options.height, &options.camera)?;
        let stride = (renderer.fps() / options.max_fps).ceil().max(1.0) as usize;
        let fps = renderer.fps() / stride as f64;
        Ok(Filmer {
            renderer,
            stride,
            clip: Clip {
                frames: Vec::new(),
                fps,
                returns: Vec::new(),
                lengths: Vec::new(),
            },
        })
    }

    fn state(&mut self, step: usize, state: &SimState, last: bool) -> Result<()> {
        if step.is_multiple_of(self.stride) || last {
            let frame = self.renderer.frame(state)?;
            self.clip.frames.push(frame);
        }
        Ok(())
    }

    fn episode_end(&mut self, dense_return: f64, length: usize) {
        self.clip.returns.push(dense_return);
        self.clip.lengths.push(length);
    }
}

/// `options.episodes` episodes of the policy's most likely action on `env`.
pub fn policy_clip(weights: &PolicyWeights, env: &str, options: &ClipOptions) -> Result<Clip> {
    let spec = pofd_core::env::spec(env)?;
    weights.check_env(spec)?;
    let mut filmer = Filmer::new(env, options)?;
    let mut sim = envs::make(env)?;
    let mut obs = vec![0.0; spec.obs_dim];
    let (mut normalized, mut decision) = (Vec::new(), Decision::default());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(options.seed);
    for episode in 0..options.episodes {
        sim.reset(Some(options.seed + episode as u64), &mut obs)?;
        let (mut dense_return, mut step) = (0.0, 0);
        loop {
            weights.normalizer.normalize(&obs, &mut normalized);
            weights
                .agent
                .decide(&normalized, true, &mut rng, &mut decision);
            filmer.state(step, &sim.state(), false)?;
            let outcome = sim.step(&decision.env_actions, &mut obs)?;
            dense_return += outcome.reward;
            step += 1;
            if outcome.terminated || outcome.truncated {
                filmer.state(step, &sim.state(), true)?;
                break;
            }
        }
        filmer.episode_end(dense_return, step);
    }
    Ok(filmer.clip)
}

/// How a state is read back from an env's observation.
enum Layout {
    /// The observation is the state (classic control).
    Classic,
    /// `qpos[skip..] ++ qvel` first (the locomotion envs: the root's first `skip` coordinates
    /// are left out of the observation, and followed by stepping the physics).
    QposQvel { skip: usize },
    /// cos q0, cos q1, sin q0, sin q1, target x, y, q0', q1', ...
    Reacher,
    /// cart x, sin q1, sin q2, cos q1, cos q2, q', ...
    DoublePendulum,
}

fn layout(env: &str) -> Layout {
    match env {
        "CartPole-v1" | "MountainCar-v0" => Layout::Classic,
        "Hopper-v4" | "Walker2d-v4" | "HalfCheetah-v4" => Layout::QposQvel { skip: 1 },
        "Reacher-v4" => Layout::Reacher,
        "InvertedDoublePendulum-v4" => Layout::DoublePendulum,
        _ => Layout::QposQvel { skip: 2 },
    }
}

/// The state an observation shows, with the root coordinates it leaves out.
fn state_of(layout: &Layout, obs: &[f64], root: &[f64], nq: usize, nv: usize) -> SimState {
    let mujoco = |qpos: Vec<f64>, qvel: Vec<f64>| SimState::Mujoco {
        qpos,
        qvel,
        qacc_warmstart: None,
        time: 0.0,
    };
    match layout {
        Layout::Classic => SimState::Classic {
            state: obs.to_vec(),
        },
        Layout::QposQvel { skip } => {
            let qpos = root.iter().chain(&obs[..nq - skip]).copied().collect();
            mujoco(qpos, obs[nq - skip..nq - skip + nv].to_vec())
        }
        Layout::Reacher => mujoco(
            vec![obs[2].atan2(obs[0]), obs[3].atan2(obs[1]), obs[4], obs[5]],
            vec![obs[6], obs[7], 0.0, 0.0],
        ),
        Layout::DoublePendulum => mujoco(
            vec![obs[0], obs[1].atan2(obs[3]), obs[2].atan2(obs[4])],
            obs[5..8].to_vec(),
        ),
    }
}

/// A demonstration's episodes replayed: each frame is the state its observation shows, and
/// the coordinates no observation holds (a walker's x) follow from stepping the physics with
/// the recorded action from that state, so the floor moves under it as it did.
pub fn demo_clip(demo: &Demonstration, env: &str, options: &ClipOptions) -> Result<Clip> {
    let spec = pofd_core::env::spec(env)?;
    let refuse = |why: String| Error::Demo {
        demo_env: demo.env_id.clone(),
        env: spec.id,
        why,
    };
    if demo.env_id != spec.id {
        return Err(refuse("it was recorded on another env".into()));
    }
    demo.validate().map_err(|e| refuse(e.to_string()))?;
    let layout = layout(spec.id);
    let mut filmer = Filmer::new(spec.id, options)?;
    let mut sim = envs::make(spec.id)?;
    let (nq, nv, skip) = match (&sim.state(), &layout) {
        (SimState::Mujoco { qpos, qvel, .. }, Layout::QposQvel { skip }) => {
            (qpos.len(), qvel.len(), *skip)
        }
        (SimState::Mujoco { qpos, qvel, .. }, _) => (qpos.len(), qvel.len(), 0),
        _ => (0, 0, 0),
    };
    let mut scratch = vec![0.0; spec.obs_dim];
    let (mut start, returns) = (0, demo.episode_returns.clone());
    for (episode, &length) in demo
        .episode_lengths
        .iter()
        .enumerate()
        .take(options.episodes)
    {
        let mut root = vec![0.0; skip];
        for t in start..start + length {
            let obs: Vec<f64> = demo.obs[t * demo.obs_dim..(t + 1) * demo.obs_dim]
                .iter()
                .map(|&x| f64::from(x))
                .collect();
            let state = state_of(&layout, &obs, &root, nq, nv);
            filmer.state(t - start, &state, t + 1 == start + length)?;
            if skip > 0 {
                let action: Vec<f64> = demo.actions[t * demo.action_dim..(t + 1) * demo.action_dim]
                    .iter()
                    .map(|&a| f64::from(a))
                    .collect();
                sim.reset_to(&state, &mut scratch)?;
                sim.step(&action, &mut scratch)?;
                if let SimState::Mujoco { qpos, .. } = sim.state() {
                    root.copy_from_slice(&qpos[..skip]);
                }
            }
        }
        let dense_return = returns
            .as_ref()
            .map_or(f64::NAN, |r| r.get(episode).copied().unwrap_or(f64::NAN));
        filmer.episode_end(dense_return, length);
        start += length;
    }
    Ok(filmer.clip)
}
