//! The environment interface and the table of every environment pofd knows.
//!
//! Observations and actions are `f64` slices: MuJoCo works in float64 and gymnasium's classic
//! envs hand out float32 values, which `f64` holds exactly. A discrete action is one entry
//! holding the index. Callers own the observation buffers, so stepping allocates nothing.

use crate::{Error, Space};

/// What ends an episode early (before the time limit), which decides what a TYPE1 goal reward
/// can mean for an env.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Never terminates; only the time limit ends an episode.
    Never,
    /// Terminates when the agent fails (falls, drops the pole).
    Failure,
    /// Terminates when the agent reaches the goal (MountainCar's flag).
    Goal,
}

/// An action space whose bounds are the same on every entry (true of every env here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionSpec {
    Discrete { n: usize },
    Box { dim: usize, low: f64, high: f64 },
}

/// Observation bounds: unbounded (every MuJoCo env) or given per entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObsBounds {
    Unbounded,
    PerEntry {
        low: &'static [f64],
        high: &'static [f64],
    },
}

/// Static description of an environment id: what the learner and the demo store need to know
/// without linking the simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    pub id: &'static str,
    pub obs_dim: usize,
    pub obs_bounds: ObsBounds,
    pub action: ActionSpec,
    /// TimeLimit of gymnasium's registration: the step on which the elapsed count reaches it
    /// is truncated.
    pub max_episode_steps: usize,
    /// Simulated seconds per env step (`timestep * frame_skip`); MountainCar has no time unit.
    pub dt: Option<f64>,
    pub termination: Termination,
    /// gymnasium's `reward_threshold`, where it has one.
    pub reward_threshold: Option<f64>,
    /// Whether the env reports a forward position (root x, or Humanoid's mass centre) for
    /// TYPE3 progress rewards.
    pub has_forward_position: bool,
    /// Whether the env reports a fingertip-to-target distance (Reacher's natural sparse reward).
    pub has_goal_distance: bool,
    /// The dense reward as forward velocity, where it is one: what turns a demonstration's
    /// dense rewards back into the distance it travelled (its progress rewards).
    pub forward_reward: Option<ForwardReward>,
    /// The observation entries `start..end` holding the vector from the target to the
    /// fingertip, whose norm is the goal distance (Reacher's 8..11).
    pub goal_vector: Option<(usize, usize)>,
}

/// A dense reward of the form `velocity_weight * dx / dt + healthy - ctrl_weight * |a|^2`
/// (gymnasium's Hopper, Walker2d, HalfCheetah and Humanoid -v4, the healthy bonus paid on
/// every step of an episode, the terminating one included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardReward {
    pub velocity_weight: f64,
    pub healthy: f64,
    pub ctrl_weight: f64,
}

impl ForwardReward {
    /// The forward distance of one step, from its dense reward and action.
    pub fn distance(&self, reward: f64, action: &[f32], dt: f64) -> f64 {
        let ctrl: f64 = action.iter().map(|&a| f64::from(a) * f64::from(a)).sum();
        dt * (reward - self.healthy + self.ctrl_weight * ctrl) / self.velocity_weight
    }
}

/// Hopper's and Walker2d's: forward velocity, a healthy bonus of 1, a control cost of 1e-3.
const WALKER_REWARD: ForwardReward = ForwardReward {
    velocity_weight: 1.0,
    healthy: 1.0,
    ctrl_weight: 1e-3,
};

impl EnvSpec {
    pub fn action_space(&self) -> Space {
        match self.action {
            ActionSpec::Discrete { n } => Space::Discrete { n },
            ActionSpec::Box { dim, low, high } => Space::uniform_box(dim, low, high),
        }
    }

    pub fn observation_space(&self) -> Space {
        match self.obs_bounds {
            ObsBounds::Unbounded => {
                Space::uniform_box(self.obs_dim, f64::NEG_INFINITY, f64::INFINITY)
            }
            ObsBounds::PerEntry { low, high } => Space::Box {
                low: low.to_vec(),
                high: high.to_vec(),
            },
        }
    }

    /// Number of `f64` entries of one action (1 for a discrete index).
    pub fn action_dim(&self) -> usize {
        match self.action {
            ActionSpec::Discrete { .. } => 1,
            ActionSpec::Box { dim, .. } => dim,
        }
    }

    /// Checks an action against the space: length, finiteness, and for discrete spaces a whole
    /// index in range. Out-of-range continuous values are allowed (gymnasium does not clip;
    /// MuJoCo clamps to ctrlrange itself).
    pub fn check_action(&self, action: &[f64]) -> Result<(), Error> {
        let expected = self.action_dim();
        if action.len() != expected {
            return Err(Error::ActionLength {
                env: self.id,
                space: self.action_space().to_string(),
                expected,
                got: action.len(),
            });
        }
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFiniteAction {
                env: self.id,
                index,
                value: action[index],
            });
        }
        if let ActionSpec::Discrete { n } = self.action {
            let a = action[0];
            if a.fract() != 0.0 || a < 0.0 || a >= n as f64 {
                return Err(Error::DiscreteAction {
                    env: self.id,
                    value: a,
                    n,
                });
            }
        }
        Ok(())
    }
}

const MUJOCO_DEFAULTS: EnvSpec = EnvSpec {
    id: "",
    obs_dim: 0,
    obs_bounds: ObsBounds::Unbounded,
    action: ActionSpec::Box {
        dim: 0,
        low: -1.0,
        high: 1.0,
    },
    max_episode_steps: 1000,
    dt: None,
    termination: Termination::Failure,
    reward_threshold: None,
    has_forward_position: true,
    has_goal_distance: false,
    forward_reward: None,
    goal_vector: None,
};

const fn unit_box(dim: usize) -> ActionSpec {
    ActionSpec::Box {
        dim,
        low: -1.0,
        high: 1.0,
    }
}

/// gymnasium's CartPole bounds, as float32 values (`x_threshold * 2`, `theta_threshold * 2`).
const CARTPOLE_HIGH: [f64; 4] = [
    4.8f32 as f64,
    f32::MAX as f64,
    0.418_879_02_f32 as f64,
    f32::MAX as f64,
];
const CARTPOLE_LOW: [f64; 4] = [
    -CARTPOLE_HIGH[0],
    -CARTPOLE_HIGH[1],
    -CARTPOLE_HIGH[2],
    -CARTPOLE_HIGH[3],
];

/// Every environment id pofd provides, in the order `pofd envs` lists them.
pub static ENV_SPECS: [EnvSpec; 10] = [
    EnvSpec {
        id: "CartPole-v1",
        obs_dim: 4,
        obs_bounds: ObsBounds::PerEntry {
            low: &CARTPOLE_LOW,
            high: &CARTPOLE_HIGH,
        },
        action: ActionSpec::Discrete { n: 2 },
        max_episode_steps: 500,
        dt: Some(0.02),
        termination: Termination::Failure,
        reward_threshold: Some(475.0),
        has_forward_position: false,
        has_goal_distance: false,
        forward_reward: None,
        goal_vector: None,
    },
    EnvSpec {
        id: "MountainCar-v0",
        obs_dim: 2,
        obs_bounds: ObsBounds::PerEntry {
            low: &[-1.2f32 as f64, -0.07f32 as f64],
            high: &[0.6f32 as f64, 0.07f32 as f64],
        },
        action: ActionSpec::Discrete { n: 3 },
        max_episode_steps: 200,
        dt: None,
        termination: Termination::Goal,
        reward_threshold: Some(-110.0),
        has_forward_position: false,
        has_goal_distance: false,
        forward_reward: None,
        goal_vector: None,
    },
    EnvSpec {
        id: "Hopper-v4",
        obs_dim: 11,
        action: unit_box(3),
        dt: Some(0.002 * 4.0),
        reward_threshold: Some(3800.0),
        forward_reward: Some(WALKER_REWARD),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "HalfCheetah-v4",
        obs_dim: 17,
        action: unit_box(6),
        dt: Some(0.01 * 5.0),
        termination: Termination::Never,
        reward_threshold: Some(4800.0),
        forward_reward: Some(ForwardReward {
            velocity_weight: 1.0,
            healthy: 0.0,
            ctrl_weight: 0.1,
        }),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "Walker2d-v4",
        obs_dim: 17,
        action: unit_box(6),
        dt: Some(0.002 * 4.0),
        forward_reward: Some(WALKER_REWARD),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "InvertedDoublePendulum-v4",
        obs_dim: 11,
        action: unit_box(1),
        dt: Some(0.01 * 5.0),
        reward_threshold: Some(9100.0),
        has_forward_position: false,
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "Reacher-v4",
        obs_dim: 11,
        action: unit_box(2),
        max_episode_steps: 50,
        dt: Some(0.01 * 2.0),
        termination: Termination::Never,
        reward_threshold: Some(-3.75),
        has_forward_position: false,
        has_goal_distance: true,
        goal_vector: Some((8, 11)),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "Humanoid-v4",
        obs_dim: 376,
        action: ActionSpec::Box {
            dim: 17,
            low: -0.4,
            high: 0.4,
        },
        dt: Some(0.003 * 5.0),
        // Of the mass centre's velocity, the progress rewards' forward position.
        forward_reward: Some(ForwardReward {
            velocity_weight: 1.25,
            healthy: 5.0,
            ctrl_weight: 0.1,
        }),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "Swimmer-v4",
        obs_dim: 8,
        action: unit_box(2),
        dt: Some(0.01 * 4.0),
        termination: Termination::Never,
        reward_threshold: Some(360.0),
        ..MUJOCO_DEFAULTS
    },
    EnvSpec {
        id: "Ant-v4",
        obs_dim: 27,
        action: unit_box(8),
        dt: Some(0.01 * 5.0),
        reward_threshold: Some(6000.0),
        ..MUJOCO_DEFAULTS
    },
];

/// Looks an env id up; an unknown id is an error that lists the valid ones.
pub fn spec(id: &str) -> Result<&'static EnvSpec, Error> {
    ENV_SPECS
        .iter()
        .find(|s| s.id == id)
        .ok_or_else(|| Error::UnknownEnv {
            id: id.to_string(),
            valid: ENV_SPECS
                .iter()
                .map(|s| s.id)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// Named scalar terms of one step (gymnasium's `info` dict), in a fixed-capacity list so that
/// a step allocates nothing.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Info {
    terms: [(&'static str, f64); Info::CAPACITY],
    len: usize,
}

impl Info {
    pub const CAPACITY: usize = 10;

    /// Builds the list from `(name, value)` pairs; panics on more than [`Info::CAPACITY`]
    /// terms, which is a bug in an env, not an input error.
    pub fn from_terms(terms: &[(&'static str, f64)]) -> Info {
        let mut info = Info::default();
        info.terms[..terms.len()].copy_from_slice(terms);
        info.len = terms.len();
        info
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.iter().find(|(n, _)| *n == name).map(|(_, v)| v)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.terms[..self.len].iter().copied()
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// A simulator warning (MuJoCo's unstable simulation, bad qacc, ...) raised during a step.
/// The step that raised it is truncated: the simulator has reset its state, so the episode
/// cannot go on.
#[derive(Debug, Clone, PartialEq)]
pub struct SimWarning {
    /// MuJoCo's warning kind, e.g. "bad qacc".
    pub kind: &'static str,
    /// MuJoCo's `lastinfo` (for bad-number warnings: the offending dof).
    pub info: i32,
    /// The text MuJoCo would have printed, if it produced one.
    pub message: String,
}

/// What one step returns besides the observation (written to the caller's buffer).
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The environment's built-in (dense) reward; the paper evaluates on it.
    pub reward: f64,
    /// The sparse training reward, when a sparse wrapper is on.
    pub sparse_reward: Option<f64>,
    pub terminated: bool,
    /// Time limit reached, or a simulator warning ended the episode.
    pub truncated: bool,
    pub warning: Option<SimWarning>,
    pub info: Info,
}

/// A full simulator state to reset to.
#[derive(Debug, Clone, PartialEq)]
pub enum SimState {
    /// The state vector of a classic-control env (CartPole: x, x_dot, theta, theta_dot;
    /// MountainCar: position, velocity).
    Classic { state: Vec<f64> },
    /// A MuJoCo state. `qacc_warmstart` is part of it: without it the next step differs by
    /// up to 1e-13 (6e-5 for Humanoid, whose PGS solver does not converge).
    Mujoco {
        qpos: Vec<f64>,
        qvel: Vec<f64>,
        qacc_warmstart: Option<Vec<f64>>,
        time: f64,
    },
}

impl SimState {
    pub fn kind(&self) -> &'static str {
        match self {
            SimState::Classic { .. } => "classic",
            SimState::Mujoco { .. } => "MuJoCo",
        }
    }
}

/// One environment instance with gymnasium's semantics, time limit included.
pub trait Env: Send {
    fn spec(&self) -> &'static EnvSpec;

    /// Starts an episode. `Some(seed)` reseeds the env's own generator, `None` continues it
    /// (as gymnasium's `reset()` without a seed does).
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), Error>;

    /// Starts an episode from a given simulator state.
    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), Error>;

    /// Applies one action; writes the next observation to `obs`.
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, Error>;

    /// The current simulator state (enough for [`Env::reset_to`] to continue bit for bit).
    fn state(&self) -> SimState;

    /// Steps taken since the last reset.
    fn elapsed_steps(&self) -> usize;

    /// Forward position for TYPE3 progress: root x, or the mass centre x for Humanoid.
    fn forward_position(&self) -> Option<f64> {
        None
    }

    /// Distance from the fingertip to the target (Reacher).
    fn goal_distance(&self) -> Option<f64> {
        None
    }

    /// The sparse reward's own state, which the observation does not show (TYPE3: the units
    /// still to go to the next milestone), for a critic that sees it; `None` for an env that
    /// pays no sparse reward or whose sparse reward is a function of the observation.
    fn reward_state(&self) -> Option<f64> {
        None
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn spec(&self) -> &'static EnvSpec {
        (**self).spec()
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), Error> {
        (**self).reset(seed, obs)
    }
    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), Error> {
        (**self).reset_to(state, obs)
    }
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, Error> {
        (**self).step(action, obs)
    }
    fn state(&self) -> SimState {
        (**self).state()
    }
    fn elapsed_steps(&self) -> usize {
        (**self).elapsed_steps()
    }
    fn forward_position(&self) -> Option<f64> {
        (**self).forward_position()
    }
    fn goal_distance(&self) -> Option<f64> {
        (**self).goal_distance()
    }
    fn reward_state(&self) -> Option<f64> {
        (**self).reward_state()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_id_lists_the_valid_ones() {
        let err = spec("Hopper-v9").unwrap_err().to_string();
        assert!(err.contains("Hopper-v9"), "{err}");
        for s in &ENV_SPECS {
            assert!(err.contains(s.id), "{err} lacks {}", s.id);
        }
    }

    #[test]
    fn actions_are_checked_against_the_space() {
        let hopper = spec("Hopper-v4").unwrap();
        assert!(hopper.check_action(&[0.0, 1.5, -3.0]).is_ok());
        assert!(matches!(
            hopper.check_action(&[0.0, 1.0]),
            Err(Error::ActionLength {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            hopper.check_action(&[0.0, f64::NAN, 0.0]),
            Err(Error::NonFiniteAction { index: 1, .. })
        ));
        let cartpole = spec("CartPole-v1").unwrap();
        assert!(cartpole.check_action(&[1.0]).is_ok());
        for bad in [2.0, -1.0, 0.5] {
            assert!(matches!(
                cartpole.check_action(&[bad]),
                Err(Error::DiscreteAction { n: 2, .. })
            ));
        }
    }

    #[test]
    fn dt_is_timestep_times_frame_skip() {
        let dts: Vec<_> = ENV_SPECS.iter().filter_map(|s| s.dt).collect();
        let printed: Vec<String> = dts.iter().map(|d| d.to_string()).collect();
        assert_eq!(
            printed,
            [
                "0.02", "0.008", "0.05", "0.008", "0.05", "0.02", "0.015", "0.04", "0.05"
            ]
        );
    }

    #[test]
    fn info_keeps_terms_in_order() {
        let info = Info::from_terms(&[("x_position", 1.5), ("x_velocity", -2.0)]);
        assert_eq!(info.get("x_velocity"), Some(-2.0));
        assert_eq!(info.get("y"), None);
        assert_eq!(
            info.iter().map(|(n, _)| n).collect::<Vec<_>>(),
            ["x_position", "x_velocity"]
        );
    }
}
