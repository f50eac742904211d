//! gymnasium's classic-control envs: CartPole-v1 and MountainCar-v0, with the exact float64
//! arithmetic (and its association) of gymnasium 0.29.1; observations are float32 values.

use pofd_core::{EnvSpec, Info, SimState};
use rand::Rng;

use super::numpy::pow2;
use super::{Dynamics, EnvRng, Transition};

fn write_f32(state: &[f64], obs: &mut [f64]) {
    for (o, s) in obs.iter_mut().zip(state) {
        *o = *s as f32 as f64;
    }
}

fn restore<const N: usize>(
    env: &'static str,
    state: &SimState,
) -> Result<[f64; N], pofd_core::Error> {
    let SimState::Classic { state } = state else {
        return Err(pofd_core::Error::StateKind {
            env,
            expected: "classic",
            got: state.kind(),
        });
    };
    let s: [f64; N] = state
        .as_slice()
        .try_into()
        .map_err(|_| pofd_core::Error::StateShape {
            env,
            what: "state",
            expected: N,
            got: state.len(),
        })?;
    if s.iter().any(|x| !x.is_finite()) {
        return Err(pofd_core::Error::NonFiniteState { env, what: "state" });
    }
    Ok(s)
}

fn transition(reward: f64, terminated: bool) -> Transition {
    Transition {
        reward,
        terminated,
        info: Info::default(),
        warning: None,
    }
}

/// CartPole-v1: push a cart left or right to keep a pole upright.
pub struct CartPole {
    spec: &'static EnvSpec,
    /// x, x_dot, theta, theta_dot
    state: [f64; 4],
    /// gymnasium's `steps_beyond_terminated`: stepping on after termination pays 0.
    terminated_before: bool,
}

impl CartPole {
    const GRAVITY: f64 = 9.8;
    const MASSPOLE: f64 = 0.1;
    const TOTAL_MASS: f64 = 0.1 + 1.0;
    const LENGTH: f64 = 0.5;
    const POLEMASS_LENGTH: f64 = 0.1 * 0.5;
    const FORCE_MAG: f64 = 10.0;
    const TAU: f64 = 0.02;
    const X_THRESHOLD: f64 = 2.4;
    const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;

    pub fn new(spec: &'static EnvSpec) -> CartPole {
        CartPole {
            spec,
            state: [0.0; 4],
            terminated_before: false,
        }
    }
}

impl Dynamics for CartPole {
    fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) {
        self.state = std::array::from_fn(|_| rng.random_range(-0.05..0.05));
        self.terminated_before = false;
        write_f32(&self.state, obs);
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.state = restore::<4>(self.spec.id, state)?;
        self.terminated_before = false;
        write_f32(&self.state, obs);
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if action[0] == 1.0 {
            Self::FORCE_MAG
        } else {
            -Self::FORCE_MAG
        };
        let (sintheta, costheta) = (theta.sin(), theta.cos());
        let temp = (force + Self::POLEMASS_LENGTH * pow2(theta_dot) * sintheta) / Self::TOTAL_MASS;
        let thetaacc = (Self::GRAVITY * sintheta - costheta * temp)
            / (Self::LENGTH * (4.0 / 3.0 - Self::MASSPOLE * pow2(costheta) / Self::TOTAL_MASS));
        let xacc = temp - Self::POLEMASS_LENGTH * thetaacc * costheta / Self::TOTAL_MASS;
        self.state = [
            x + Self::TAU * x_dot,
            x_dot + Self::TAU * xacc,
            theta + Self::TAU * theta_dot,
            theta_dot + Self::TAU * thetaacc,
        ];
        let [x, _, theta, _] = self.state;
        let terminated = !(-Self::X_THRESHOLD..=Self::X_THRESHOLD).contains(&x)
            || !(-Self::THETA_THRESHOLD..=Self::THETA_THRESHOLD).contains(&theta);
        let reward = if terminated && self.terminated_before {
            0.0
        } else {
            1.0
        };
        self.terminated_before |= terminated;
        write_f32(&self.state, obs);
        transition(reward, terminated)
    }

    fn state(&self) -> SimState {
        SimState::Classic {
            state: self.state.to_vec(),
        }
    }
}

/// MountainCar-v0: rock an underpowered car up to the flag.
pub struct MountainCar {
    spec: &'static EnvSpec,
    /// position, velocity
    state: [f64; 2],
}

impl MountainCar {
    const MIN_POSITION: f64 = -1.2;
    const MAX_POSITION: f64 = 0.6;
    const MAX_SPEED: f64 = 0.07;
    const GOAL_POSITION: f64 = 0.5;
    const GOAL_VELOCITY: f64 = 0.0;
    const FORCE: f64 = 0.001;
    const GRAVITY: f64 = 0.0025;

    pub fn new(spec: &'static EnvSpec) -> MountainCar {
        MountainCar {
            spec,
            state: [0.0; 2],
        }
    }
}

impl Dynamics for MountainCar {
    fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) {
        self.state = [rng.random_range(-0.6..-0.4), 0.0];
        write_f32(&self.state, obs);
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.state = restore::<2>(self.spec.id, state)?;
        write_f32(&self.state, obs);
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
        let [mut position, mut velocity] = self.state;
        // gymnasium sums the two terms first, then adds them to the velocity.
        velocity += (action[0] - 1.0) * Self::FORCE + (3.0 * position).cos() * (-Self::GRAVITY);
        velocity = velocity.clamp(-Self::MAX_SPEED, Self::MAX_SPEED);
        position += velocity;
        position = position.clamp(Self::MIN_POSITION, Self::MAX_POSITION);
        if position == Self::MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= Self::GOAL_POSITION && velocity >= Self::GOAL_VELOCITY;
        self.state = [position, velocity];
        write_f32(&self.state, obs);
        transition(-1.0, terminated)
    }

    fn state(&self) -> SimState {
        SimState::Classic {
            state: self.state.to_vec(),
        }
    }
}
