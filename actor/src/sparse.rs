//! The paper's sparse rewards (docs/METHOD.md, "Sparse environments") as a wrapper over any env.
//!
//! [`Sparse`] leaves the dense reward in [`Step::reward`] (the paper evaluates on it) and puts
//! the sparse one next to it in [`Step::sparse_reward`]. Which reward, [`SparseSpec`], lives in
//! `pofd-core` so that the learner knows it without linking MuJoCo.

pub use pofd_core::sparse::{SPEC_FORMS, SparseSpec};
use pofd_core::{Env, EnvSpec, SimState, Step};

use crate::Error;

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

    /// The forward position now (the start where the env reports none).
    fn position(&self) -> f64 {
        self.env.forward_position().unwrap_or(self.start)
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
                let x = self.position();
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

    /// Progress: units still to go to the next milestone (1 at the start, above 1 once the
    /// walker went back); survival: the part of the threshold survived (1 from it on); reach:
    /// the part of the hold done.
    fn reward_state(&self) -> Option<f64> {
        match self.spec {
            SparseSpec::Progress { unit } => {
                let x = self.position();
                let next = self.start + (self.units_paid as f64 + 1.0) * unit;
                Some((next - x) / unit)
            }
            SparseSpec::Survival { steps, .. } => {
                Some(self.env.elapsed_steps().min(steps) as f64 / steps as f64)
            }
            SparseSpec::Reach { hold, .. } => Some(self.streak as f64 / hold as f64),
            SparseSpec::Goal | SparseSpec::Threshold { .. } => None,
        }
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

    /// The reward state after the reset and after each step.
    fn reward_states(id: &str, spec: &str, start: Frame, frames: Vec<Frame>) -> Vec<Option<f64>> {
        let n = frames.len();
        let mut env = Sparse::new(Scripted::new(id, start, frames), spec.parse().unwrap()).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim];
        env.reset(None, &mut obs).unwrap();
        let action = vec![0.0; env.spec().action_dim()];
        let mut states = vec![env.reward_state()];
        for _ in 0..n {
            env.step(&action, &mut obs).unwrap();
            states.push(env.reward_state());
        }
        states
    }

    #[test]
    fn the_reward_state_is_what_the_next_reward_waits_on() {
        let close = |got: Vec<Option<f64>>, want: &[f64]| {
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(want) {
                assert!((g.unwrap() - w).abs() < 1e-12, "{got:?} against {want:?}");
            }
        };
        let start = Frame {
            forward: 0.3,
            ..Frame::default()
        };
        // Milestones at 1.3, 2.3, ...: the units to go, above 1 after going back.
        let xs = [0.9, 1.3, 1.8, 0.0, 2.8];
        close(
            reward_states("Hopper-v4", "progress:1", start, forward(&xs)),
            &[1.0, 0.4, 1.0, 0.5, 2.3, 0.5],
        );
        close(
            reward_states(
                "HalfCheetah-v4",
                "progress:15",
                Frame::default(),
                forward(&[3.0]),
            ),
            &[1.0, 0.8],
        );
        let still = vec![Frame::default(); 5];
        close(
            reward_states("CartPole-v1", "survival:4", Frame::default(), still),
            &[0.0, 0.25, 0.5, 0.75, 1.0, 1.0],
        );
        let near = |distance: f64| Frame {
            distance,
            ..Frame::default()
        };
        let ds = [0.005, 0.005, 0.02, 0.005, 0.005, 0.005];
        close(
            reward_states(
                "Reacher-v4",
                "reach:0.01:3",
                near(1.0),
                ds.map(near).to_vec(),
            ),
            &[0.0, 1.0 / 3.0, 2.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 0.0],
        );
        for (id, spec) in [
            ("MountainCar-v0", "goal"),
            ("CartPole-v1", "threshold:0:0.5"),
        ] {
            let states = reward_states(id, spec, Frame::default(), vec![Frame::default()]);
            assert_eq!(
                states,
                [None, None],
                "{spec}: a function of the observation"
            );
            assert_eq!(spec.parse::<SparseSpec>().unwrap().reward_state_dim(), 0);
        }
        assert_eq!(
            "progress:1"
                .parse::<SparseSpec>()
                .unwrap()
                .reward_state_dim(),
            1
        );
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

    /// What a demonstration's sparse rewards are computed to be ([`SparseSpec::demo_rewards`])
    /// is what the env pays, for every sparse type: exactly for goal, survival and progress
    /// (read back from the dense rewards, here with units small enough for random actions to
    /// pass many), and for threshold and reach on every step but an episode's last (the
    /// observation after it is not in a file).
    #[test]
    fn a_demonstration_s_sparse_rewards_are_the_env_s() {
        use pofd_core::demo::Demonstration;
        use rand::{Rng, SeedableRng};
        let cases = [
            ("Hopper-v4", SparseSpec::Progress { unit: 0.001 }),
            ("Walker2d-v4", SparseSpec::Progress { unit: 0.0001 }),
            ("HalfCheetah-v4", SparseSpec::Progress { unit: 0.05 }),
            ("Humanoid-v4", SparseSpec::Progress { unit: 0.002 }),
            (
                "InvertedDoublePendulum-v4",
                SparseSpec::Threshold {
                    index: 3,
                    value: 0.0,
                },
            ),
            ("Reacher-v4", SparseSpec::Reach { eps: 0.1, hold: 2 }),
            (
                "CartPole-v1",
                SparseSpec::Survival {
                    steps: 12,
                    every: true,
                },
            ),
            ("MountainCar-v0", SparseSpec::Goal),
        ];
        for (id, sparse) in cases {
            let mut env = Sparse::new(crate::envs::make(id).unwrap(), sparse.clone()).unwrap();
            let spec = env.spec();
            let mut rng = rand_pcg::Pcg64::seed_from_u64(17);
            let mut demo = Demonstration {
                env_id: id.into(),
                source: "test".into(),
                obs_dim: spec.obs_dim,
                action_dim: spec.action_dim(),
                discrete: spec.action_dim() == 1
                    && matches!(spec.action, pofd_core::ActionSpec::Discrete { .. }),
                obs: Vec::new(),
                actions: Vec::new(),
                rewards: Some(Vec::new()),
                episode_lengths: Vec::new(),
                episode_returns: None,
                sparse_returns: None,
            };
            let mut paid = Vec::new();
            let mut obs = vec![0.0; spec.obs_dim];
            for episode in 0..20 {
                env.reset(Some(100 + episode), &mut obs).unwrap();
                let mut len = 0;
                loop {
                    let action: Vec<f32> = match spec.action {
                        pofd_core::ActionSpec::Discrete { n } => {
                            vec![rng.random_range(0..n) as f32]
                        }
                        pofd_core::ActionSpec::Box { dim, low, high } => (0..dim)
                            .map(|_| rng.random_range(low..high) as f32)
                            .collect(),
                    };
                    demo.obs.extend(obs.iter().map(|&x| x as f32));
                    let a: Vec<f64> = action.iter().map(|&x| f64::from(x)).collect();
                    let step = env.step(&a, &mut obs).unwrap();
                    demo.actions.extend(&action);
                    demo.rewards.as_mut().unwrap().push(step.reward as f32);
                    paid.push(step.sparse_reward.unwrap() as f32);
                    len += 1;
                    if step.terminated || step.truncated || len == 300 {
                        break;
                    }
                }
                demo.episode_lengths.push(len);
            }
            let computed = sparse.demo_rewards(spec, &demo).unwrap();
            assert_eq!(computed.len(), paid.len(), "{id}");
            let exact = !matches!(
                sparse,
                SparseSpec::Threshold { .. } | SparseSpec::Reach { .. }
            );
            let mut last = 0;
            let ends: Vec<usize> = demo
                .episode_lengths
                .iter()
                .map(|l| {
                    last += l;
                    last - 1
                })
                .collect();
            for (t, (c, p)) in computed.iter().zip(&paid).enumerate() {
                if exact || !ends.contains(&t) {
                    assert_eq!(c, p, "{id} {sparse}: step {t}");
                }
            }
            let total: f32 = paid.iter().sum();
            if id != "MountainCar-v0" {
                assert!(
                    total > 0.0,
                    "{id}: some reward paid, to make the test mean something"
                );
            }
        }
        // Progress needs the dense rewards, and an env whose dense reward is its velocity.
        let demo = Demonstration {
            env_id: "Hopper-v4".into(),
            source: "test".into(),
            obs_dim: 11,
            action_dim: 3,
            discrete: false,
            obs: vec![0.0; 11],
            actions: vec![0.0; 3],
            rewards: None,
            episode_lengths: vec![1],
            episode_returns: None,
            sparse_returns: None,
        };
        let hopper = pofd_core::env::spec("Hopper-v4").unwrap();
        let err = SparseSpec::Progress { unit: 1.0 }
            .demo_rewards(hopper, &demo)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no per-step dense rewards (`rews`)"), "{err}");
        let ant = pofd_core::env::spec("Ant-v4").unwrap();
        let err = SparseSpec::Progress { unit: 1.0 }
            .demo_rewards(ant, &demo)
            .unwrap_err()
            .to_string();
        assert!(err.contains("not its forward velocity"), "{err}");
    }
}
