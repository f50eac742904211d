//! The paper's sparse rewards (METHOD.md, "Sparse environments") as a wrapper over any env.
//!
//! [`Sparse`] leaves the dense reward in [`Step::reward`] (the paper evaluates on it) and puts
//! the sparse one next to it in [`Step::sparse_reward`]. One spec string names a wrapper
//! everywhere (CLI `--sparse`, presets); see [`SPEC_FORMS`].

use std::fmt;
use std::str::FromStr;

use pofd_core::{Env, EnvSpec, SimState, Step, Termination};

use crate::Error;

/// The valid spec forms, shown with every malformed spec.
pub const SPEC_FORMS: &str = "goal | survival:STEPS[:every] | progress:UNIT | \
                              threshold:OBS_INDEX:VALUE | reach:EPS:HOLD_STEPS";

/// Which sparse reward to pay.
#[derive(Debug, Clone, PartialEq)]
pub enum SparseSpec {
    /// TYPE1: +1 on the step that reaches the goal (MountainCar's flag).
    Goal,
    /// TYPE2: +1 on the step at which the episode length reaches `steps`; with `every`, +1
    /// on that step and each one after it.
    Survival { steps: usize, every: bool },
    /// TYPE3: +1 each time the forward position passes the next multiple of `unit` beyond its
    /// start (root x; Humanoid's mass centre).
    Progress { unit: f64 },
    /// TYPE4: +1 on each step whose observation entry `index` is above `value`.
    Threshold { index: usize, value: f64 },
    /// Reacher's natural sparse reward: +1 each time the fingertip has stayed within `eps` of
    /// the target for `hold` consecutive steps; the streak restarts after the reward.
    Reach { eps: f64, hold: usize },
}

impl SparseSpec {
    /// The sparse type the paper uses for an env, as METHOD.md settles it.
    pub fn paper_default(env_id: &str) -> Option<SparseSpec> {
        Some(match env_id {
            "MountainCar-v0" => SparseSpec::Goal,
            "CartPole-v1" => SparseSpec::Survival {
                steps: 200,
                every: false,
            },
            "Hopper-v4" | "Walker2d-v4" | "Humanoid-v4" => SparseSpec::Progress { unit: 1.0 },
            "HalfCheetah-v4" => SparseSpec::Progress { unit: 15.0 },
            // obs[3] = cos(first hinge angle): the one public reimplementation's reading of
            // the paper's "second pole stays above 0.89".
            "InvertedDoublePendulum-v4" => SparseSpec::Threshold {
                index: 3,
                value: 0.89,
            },
            "Reacher-v4" => SparseSpec::Reach { eps: 0.01, hold: 5 },
            _ => return None,
        })
    }

    /// Checks that the reward can be computed for an env.
    pub fn check(&self, env: &EnvSpec) -> Result<(), Error> {
        let refuse = |reason: String| {
            Err(Error::SparseNotApplicable {
                spec: self.to_string(),
                env: env.id,
                reason,
            })
        };
        match self {
            SparseSpec::Goal if env.termination != Termination::Goal => {
                refuse("its episodes do not end at a goal".into())
            }
            SparseSpec::Progress { .. } if !env.has_forward_position => {
                refuse("it has no forward position".into())
            }
            SparseSpec::Reach { .. } if !env.has_goal_distance => {
                refuse("it has no target to reach".into())
            }
            SparseSpec::Threshold { index, .. } if *index >= env.obs_dim => refuse(format!(
                "observation index {index} is out of range (obs has {} entries)",
                env.obs_dim
            )),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for SparseSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SparseSpec::Goal => write!(f, "goal"),
            SparseSpec::Survival { steps, every } => {
                write!(f, "survival:{steps}{}", if *every { ":every" } else { "" })
            }
            SparseSpec::Progress { unit } => write!(f, "progress:{unit}"),
            SparseSpec::Threshold { index, value } => write!(f, "threshold:{index}:{value}"),
            SparseSpec::Reach { eps, hold } => write!(f, "reach:{eps}:{hold}"),
        }
    }
}

impl FromStr for SparseSpec {
    type Err = Error;

    fn from_str(spec: &str) -> Result<SparseSpec, Error> {
        let bad = |reason: &str| Error::SparseSpec {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let positive = |s: &str, what: &str| -> Result<f64, Error> {
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                _ => Err(bad(&format!("{what} must be a positive number, got `{s}`"))),
            }
        };
        let count = |s: &str, what: &str| -> Result<usize, Error> {
            match s.parse::<usize>() {
                Ok(v) if v > 0 => Ok(v),
                _ => Err(bad(&format!(
                    "{what} must be a positive whole number, got `{s}`"
                ))),
            }
        };
        let parts: Vec<&str> = spec.trim().split(':').collect();
        match parts.as_slice() {
            ["goal"] => Ok(SparseSpec::Goal),
            ["survival", steps] => Ok(SparseSpec::Survival {
                steps: count(steps, "STEPS")?,
                every: false,
            }),
            ["survival", steps, "every"] => Ok(SparseSpec::Survival {
                steps: count(steps, "STEPS")?,
                every: true,
            }),
            ["survival", _, other] => Err(bad(&format!(
                "the third field may only be `every`, got `{other}`"
            ))),
            ["progress", unit] => Ok(SparseSpec::Progress {
                unit: positive(unit, "UNIT")?,
            }),
            ["threshold", index, value] => Ok(SparseSpec::Threshold {
                index: index.parse().map_err(|_| {
                    bad(&format!("OBS_INDEX must be a whole number, got `{index}`"))
                })?,
                value: value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(&format!("VALUE must be a number, got `{value}`")))?,
            }),
            ["reach", eps, hold] => Ok(SparseSpec::Reach {
                eps: positive(eps, "EPS")?,
                hold: count(hold, "HOLD_STEPS")?,
            }),
            [name, ..] if ["goal", "survival", "progress", "threshold", "reach"].contains(name) => {
                Err(bad(&format!("wrong number of fields for `{name}`")))
            }
            _ => Err(bad("unknown sparse reward type")),
        }
    }
}

/// An env whose steps also carry the sparse reward of a [`SparseSpec`].
pub struct Sparse<E> {
    env: E,
    spec: SparseSpec,
    /// Progress: forward position at reset, and how many units have been paid.
    start: f64,
    units_paid: u64,
    /// Reach: consecutive steps within eps.
    streak: usize,
}

impl<E: Env> Sparse<E> {
    pub fn new(env: E, spec: SparseSpec) -> Result<Sparse<E>, Error> {
        spec.check(env.spec())?;
        Ok(Sparse {
            env,
            spec,
            start: 0.0,
            units_paid: 0,
            streak: 0,
        })
    }

    pub fn sparse_spec(&self) -> &SparseSpec {
        &self.spec
    }

    fn start_episode(&mut self) {
        self.start = self.env.forward_position().unwrap_or(0.0);
        self.units_paid = 0;
        self.streak = 0;
    }

    fn sparse_reward(&mut self, step: &Step, obs: &[f64]) -> f64 {
        match self.spec {
            SparseSpec::Goal => f64::from(u8::from(step.terminated)),
            SparseSpec::Survival { steps, every } => {
                let t = self.env.elapsed_steps();
                f64::from(u8::from(if every { t >= steps } else { t == steps }))
            }
            SparseSpec::Progress { unit } => {
                let x = self.env.forward_position().unwrap_or(self.start);
                let reached = ((x - self.start) / unit).floor();
                if reached > self.units_paid as f64 {
                    let new = reached as u64 - self.units_paid;
                    self.units_paid = reached as u64;
                    new as f64
                } else {
                    0.0
                }
            }
            SparseSpec::Threshold { index, value } => f64::from(u8::from(obs[index] > value)),
            SparseSpec::Reach { eps, hold } => {
                let d = self.env.goal_distance().unwrap_or(f64::INFINITY);
                self.streak = if d < eps { self.streak + 1 } else { 0 };
                if self.streak == hold {
                    self.streak = 0;
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

impl<E: Env> Env for Sparse<E> {
    fn spec(&self) -> &'static EnvSpec {
        self.env.spec()
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.env.reset(seed, obs)?;
        self.start_episode();
        Ok(())
    }

    fn reset_to(&mut self, state: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
        self.env.reset_to(state, obs)?;
        self.start_episode();
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, pofd_core::Error> {
        let mut step = self.env.step(action, obs)?;
        step.sparse_reward = Some(self.sparse_reward(&step, obs));
        Ok(step)
    }

    fn state(&self) -> SimState {
        self.env.state()
    }

    fn elapsed_steps(&self) -> usize {
        self.env.elapsed_steps()
    }

    fn forward_position(&self) -> Option<f64> {
        self.env.forward_position()
    }

    fn goal_distance(&self) -> Option<f64> {
        self.env.goal_distance()
    }
}

#[cfg(test)]
mod tests {
    use pofd_core::{EnvSpec, Info};

    use super::*;

    /// A hand-made trajectory: what the env reports after each step.
    #[derive(Clone, Copy, Default)]
    struct Frame {
        forward: f64,
        distance: f64,
        obs0: f64,
        terminated: bool,
    }

    /// An env that replays hand-made frames (the physics is beside the point here).
    struct Scripted {
        spec: &'static EnvSpec,
        start: Frame,
        frames: Vec<Frame>,
        t: usize,
    }

    impl Scripted {
        fn new(id: &str, start: Frame, frames: Vec<Frame>) -> Scripted {
            Scripted {
                spec: pofd_core::env::spec(id).unwrap(),
                start,
                frames,
                t: 0,
            }
        }

        fn now(&self) -> Frame {
            if self.t == 0 {
                self.start
            } else {
                self.frames[self.t - 1]
            }
        }
    }

    impl Env for Scripted {
        fn spec(&self) -> &'static EnvSpec {
            self.spec
        }
        fn reset(&mut self, _: Option<u64>, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
            self.t = 0;
            obs[0] = self.start.obs0;
            Ok(())
        }
        fn reset_to(&mut self, _: &SimState, obs: &mut [f64]) -> Result<(), pofd_core::Error> {
            self.reset(None, obs)
        }
        fn step(&mut self, _: &[f64], obs: &mut [f64]) -> Result<Step, pofd_core::Error> {
            self.t += 1;
            obs[0] = self.now().obs0;
            Ok(Step {
                reward: 0.5,
                sparse_reward: None,
                terminated: self.now().terminated,
                truncated: false,
                warning: None,
                info: Info::default(),
            })
        }
        fn state(&self) -> SimState {
            SimState::Classic { state: vec![] }
        }
        fn elapsed_steps(&self) -> usize {
            self.t
        }
        fn forward_position(&self) -> Option<f64> {
            Some(self.now().forward)
        }
        fn goal_distance(&self) -> Option<f64> {
            Some(self.now().distance)
        }
    }

    fn run(id: &str, spec: &str, start: Frame, frames: Vec<Frame>) -> Vec<f64> {
        let n = frames.len();
        let scripted = Scripted::new(id, start, frames);
        let mut env = Sparse::new(scripted, spec.parse().unwrap()).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim];
        env.reset(None, &mut obs).unwrap();
        (0..n)
            .map(|_| {
                let action = vec![0.0; env.spec().action_dim()];
                let step = env.step(&action, &mut obs).unwrap();
                assert_eq!(step.reward, 0.5, "the dense reward stays");
                step.sparse_reward.unwrap()
            })
            .collect()
    }

    fn forward(xs: &[f64]) -> Vec<Frame> {
        xs.iter()
            .map(|&forward| Frame {
                forward,
                ..Frame::default()
            })
            .collect()
    }

    #[test]
    fn progress_pays_once_per_unit_crossed_beyond_the_start() {
        let start = Frame {
            forward: 0.3,
            ..Frame::default()
        };
        // Units are counted from the start (0.3): milestones at 1.3, 2.3, 3.3, ...
        let xs = [0.9, 1.29, 1.3, 1.8, 0.0, 1.35, 2.31, 5.0, 4.0, 5.4];
        let paid = run("Hopper-v4", "progress:1", start, forward(&xs));
        assert_eq!(paid, [0., 0., 1., 0., 0., 0., 1., 2., 0., 1.]);
        // HalfCheetah's 15 units.
        let paid = run(
            "HalfCheetah-v4",
            "progress:15",
            Frame::default(),
            forward(&[14.9, 15.0, 44.0, 45.5]),
        );
        assert_eq!(paid, [0., 1., 1., 1.]);
    }

    #[test]
    fn survival_pays_at_the_threshold_or_every_step_after_it() {
        let frames = vec![Frame::default(); 6];
        assert_eq!(
            run(
                "CartPole-v1",
                "survival:4",
                Frame::default(),
                frames.clone()
            ),
            [0., 0., 0., 1., 0., 0.]
        );
        assert_eq!(
            run("CartPole-v1", "survival:4:every", Frame::default(), frames),
            [0., 0., 0., 1., 1., 1.]
        );
    }

    #[test]
    fn reach_pays_after_a_streak_and_restarts_it() {
        let near = |d: f64| Frame {
            distance: d,
            ..Frame::default()
        };
        let ds = [
            0.005, 0.009, 0.02, 0.005, 0.005, 0.005, 0.005, 0.005, 0.005, 0.01,
        ];
        let paid = run(
            "Reacher-v4",
            "reach:0.01:3",
            near(1.0),
            ds.iter().map(|&d| near(d)).collect(),
        );
        // The third consecutive step within eps pays; 0.01 is not within 0.01.
        assert_eq!(paid, [0., 0., 0., 0., 0., 1., 0., 0., 1., 0.]);
    }

    #[test]
    fn threshold_and_goal() {
        let obs = |v: f64| Frame {
            obs0: v,
            ..Frame::default()
        };
        let paid = run(
            "CartPole-v1",
            "threshold:0:0.5",
            obs(0.0),
            vec![obs(0.4), obs(0.5), obs(0.6), obs(0.9)],
        );
        assert_eq!(paid, [0., 0., 1., 1.]);
        let end = |terminated| Frame {
            terminated,
            ..Frame::default()
        };
        let paid = run(
            "MountainCar-v0",
            "goal",
            end(false),
            vec![end(false), end(false), end(true)],
        );
        assert_eq!(paid, [0., 0., 1.]);
    }

    #[test]
    fn specs_round_trip_and_malformed_ones_show_the_valid_forms() {
        for s in [
            "goal",
            "survival:200",
            "survival:200:every",
            "progress:1",
            "progress:15",
            "threshold:3:0.89",
            "reach:0.01:5",
        ] {
            assert_eq!(s.parse::<SparseSpec>().unwrap().to_string(), s);
        }
        for bad in [
            "",
            "gaol",
            "survival",
            "survival:0",
            "survival:10:often",
            "progress:-1",
            "progress:x",
            "threshold:3",
            "threshold:a:0.5",
            "threshold:1:nan",
            "reach:0.01",
            "reach:0.01:0",
            "goal:1",
        ] {
            let err = bad.parse::<SparseSpec>().unwrap_err().to_string();
            assert!(err.contains(SPEC_FORMS), "{bad}: {err}");
            assert!(err.contains(&format!("`{bad}`")), "{bad}: {err}");
        }
    }

    #[test]
    fn a_spec_that_cannot_apply_to_the_env_is_refused() {
        let refuse = |id: &str, spec: &str| {
            let spec: SparseSpec = spec.parse().unwrap();
            spec.check(pofd_core::env::spec(id).unwrap())
                .unwrap_err()
                .to_string()
        };
        assert!(refuse("Hopper-v4", "goal").contains("goal"));
        assert!(refuse("CartPole-v1", "progress:1").contains("forward position"));
        assert!(refuse("Hopper-v4", "reach:0.01:5").contains("target"));
        assert!(refuse("Hopper-v4", "threshold:11:0").contains("out of range"));
        for s in &pofd_core::env::ENV_SPECS {
            if let Some(spec) = SparseSpec::paper_default(s.id) {
                spec.check(s).unwrap();
            }
        }
    }

    #[test]
    fn goal_on_the_real_mountain_car() {
        let env = crate::envs::make("MountainCar-v0").unwrap();
        let mut env = Sparse::new(env, SparseSpec::Goal).unwrap();
        let mut obs = vec![0.0; 2];
        env.reset_to(
            &SimState::Classic {
                state: vec![0.49, 0.03],
            },
            &mut obs,
        )
        .unwrap();
        let step = env.step(&[2.0], &mut obs).unwrap();
        assert!(step.terminated);
        assert_eq!((step.reward, step.sparse_reward), (-1.0, Some(1.0)));
    }

    #[test]
    fn progress_on_the_real_hopper_counts_from_its_start() {
        let env = crate::envs::make("Hopper-v4").unwrap();
        let mut env = Sparse::new(env, SparseSpec::Progress { unit: 1.0 }).unwrap();
        let mut obs = vec![0.0; 11];
        // Start at x = 5 sliding forward fast: the first unit is paid at x >= 6, not at 5.
        let state = SimState::Mujoco {
            qpos: vec![5.0, 1.25, 0.0, 0.0, 0.0, 0.0],
            qvel: vec![60.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            qacc_warmstart: None,
            time: 0.0,
        };
        env.reset_to(&state, &mut obs).unwrap();
        let mut total = 0.0;
        let mut paid_at = None;
        for t in 0..20 {
            let step = env.step(&[0.0; 3], &mut obs).unwrap();
            let x = step.info.get("x_position").unwrap();
            total += step.sparse_reward.unwrap();
            if total > 0.0 && paid_at.is_none() {
                paid_at = Some((t, x));
            }
        }
        let (_, x) = paid_at.expect("sliding at 60 m/s passes a unit within 20 steps");
        assert!(x >= 6.0, "paid at x = {x}");
        assert_eq!(total, (env.forward_position().unwrap() - 5.0).floor());
    }
}
