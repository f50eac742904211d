//! The training configuration. Every field has a default close to Stable-Baselines3's PPO;
//! presets and `--config` files are TOML with the same keys, and an unknown key is an error
//! that names it. [`TrainConfig::check`] validates everything once into [`TrainParams`].

use pofd_core::policy::PolicyConfig;
use pofd_core::sparse::SparseSpec;
use pofd_core::{Backend, EnvSpec};
use pofd_discriminator::DiscriminatorConfig;
use serde::{Deserialize, Serialize};

use crate::Error;
pub use crate::off_policy::config::{
    DdpgfdConfig, DqfdConfig, ReplayConfig, RlpdConfig, SacConfig,
};
use pofd_core::threads::MAX_THREADS;

/// What the policy is trained on. All three are the same trainer (docs/METHOD.md, baselines).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// The environment reward alone (lambda1 = 0): with a sparse spec, the paper's
    /// "PPO in sparse environments" baseline.
    #[default]
    Ppo,
    /// POfD: the environment reward plus lambda1 * -log D(s, a).
    Pofd,
    /// GAIL: lambda1 * -log D(s, a) alone, the environment reward dropped.
    Gail,
    /// DQfD (Hester et al. 2018), off-policy, discrete actions: the demonstration in a
    /// prioritised replay and a large-margin loss on its actions (`[dqfd]`, `[replay]`);
    /// without a demonstration, double dueling DQN. Its memory keeps observations and
    /// rewards as they came, so `normalize` does not apply to it.
    Dqfd,
    /// DDPGfD (Vecerik et al. 2017), off-policy, continuous actions: DDPG's actor and
    /// critic on the same kind of memory, with n-step and L2 losses (`[ddpgfd]`,
    /// `[replay]`); without a demonstration, DDPG (or TD3, by its options). `normalize`
    /// does not apply to it either.
    Ddpgfd,
    /// SAC (Haarnoja et al. 2018), off-policy, continuous actions: a squashed-Gaussian
    /// policy, twin critics and a learnt entropy temperature (`[sac]`), drawing uniformly
    /// from its memory; not normalised either.
    Sac,
    /// RLPD (Ball et al. 2023): SAC with half of every minibatch from the demonstration,
    /// LayerNorm in an ensemble of critics and several critic steps per env step
    /// (`[rlpd]`); it needs a demonstration.
    Rlpd,
}

impl Algo {
    pub const NAMES: &str = "ppo, pofd, gail, dqfd, ddpgfd, sac, rlpd";

    /// Whether the algorithm trains a discriminator on demonstrations.
    pub fn uses_discriminator(self) -> bool {
        matches!(self, Algo::Pofd | Algo::Gail)
    }

    /// Whether the algorithm learns off-policy, from a replay memory.
    pub fn is_off_policy(self) -> bool {
        matches!(self, Algo::Dqfd | Algo::Ddpgfd | Algo::Sac | Algo::Rlpd)
    }
}

impl std::str::FromStr for Algo {
    type Err = Error;
    fn from_str(s: &str) -> Result<Algo, Error> {
        match s {
            "ppo" => Ok(Algo::Ppo),
            "pofd" => Ok(Algo::Pofd),
            "gail" => Ok(Algo::Gail),
            "dqfd" => Ok(Algo::Dqfd),
            "ddpgfd" => Ok(Algo::Ddpgfd),
            "sac" => Ok(Algo::Sac),
            "rlpd" => Ok(Algo::Rlpd),
            other => Err(Error::Config(format!(
                "unknown algo `{other}`; valid: {}",
                Algo::NAMES
            ))),
        }
    }
}

/// The policy optimiser: PPO's clipped surrogate, or TRPO's natural-gradient step in a KL
/// trust region (the paper's choice; `[trpo]` holds its settings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    #[default]
    Ppo,
    Trpo,
}

impl std::str::FromStr for Optimizer {
    type Err = Error;
    fn from_str(s: &str) -> Result<Optimizer, Error> {
        match s {
            "ppo" => Ok(Optimizer::Ppo),
            "trpo" => Ok(Optimizer::Trpo),
            other => Err(Error::Config(format!(
                "unknown optimizer `{other}`; valid: ppo, trpo"
            ))),
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(match self {
            Algo::Ppo => "ppo",
            Algo::Pofd => "pofd",
            Algo::Gail => "gail",
            Algo::Dqfd => "dqfd",
            Algo::Ddpgfd => "ddpgfd",
            Algo::Sac => "sac",
            Algo::Rlpd => "rlpd",
        })
    }
}

impl std::fmt::Display for Optimizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(match self {
            Optimizer::Ppo => "ppo",
            Optimizer::Trpo => "trpo",
        })
    }
}

/// Where a run's demonstrations come from, as `demos` names them: `builtin:NAME` (shipped in
/// the binary), `store:ID` (in a demo store), or else a `.npz` file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DemoSource {
    Builtin(String),
    Store(String),
    File(std::path::PathBuf),
}

impl DemoSource {
    const BUILTIN: &str = "builtin:";
    const STORE: &str = "store:";
}

impl std::str::FromStr for DemoSource {
    type Err = Error;
    fn from_str(s: &str) -> Result<DemoSource, Error> {
        let named = |prefix: &str, name: &str, what: &str| {
            if name.is_empty() {
                Err(Error::Config(format!(
                    "demos = `{s}`: `{prefix}` needs {what}"
                )))
            } else {
                Ok(name.to_string())
            }
        };
        if let Some(name) = s.strip_prefix(DemoSource::BUILTIN) {
            named(DemoSource::BUILTIN, name, "a name").map(DemoSource::Builtin)
        } else if let Some(id) = s.strip_prefix(DemoSource::STORE) {
            named(DemoSource::STORE, id, "a demonstration id").map(DemoSource::Store)
        } else if s.is_empty() {
            Err(Error::Config(
                "demos is empty: name a .npz file, builtin:NAME or store:ID".into(),
            ))
        } else {
            Ok(DemoSource::File(s.into()))
        }
    }
}

impl std::fmt::Display for DemoSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DemoSource::Builtin(name) => write!(f, "{}{name}", DemoSource::BUILTIN),
            DemoSource::Store(id) => write!(f, "{}{id}", DemoSource::STORE),
            DemoSource::File(path) => write!(f, "{}", path.display()),
        }
    }
}

/// How a weight (lambda1, the entropy bonus, the learning rate) moves over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    #[default]
    Constant,
    /// Linear from the weight down to its floor over its decay steps (0: the rest of the
    /// run), once its decay has started.
    Linear,
}

/// When a linear schedule decays: from env step `start`, over `steps` (0: to the run's end).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Decay {
    pub start: u64,
    pub steps: u64,
}

impl Schedule {
    /// The weight after `env_steps` of a run of `run_steps`.
    pub(crate) fn at(
        self,
        start: f64,
        floor: f64,
        decay: Decay,
        run_steps: u64,
        env_steps: u64,
    ) -> f64 {
        match self {
            Schedule::Constant => start,
            Schedule::Linear => {
                let span = if decay.steps == 0 {
                    run_steps.saturating_sub(decay.start).max(1)
                } else {
                    decay.steps
                };
                let into = env_steps.saturating_sub(decay.start);
                let left = (1.0 - into as f64 / span as f64).max(0.0);
                floor + (start - floor) * left
            }
        }
    }
}

/// The demonstration term of POfD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PofdConfig {
    /// Weight of the shaping reward -log D (the paper's lambda1). The entropy bonus (the
    /// paper's lambda2) is `entropy.lambda2`.
    pub lambda1: f64,
    pub schedule: Schedule,
    pub lambda1_floor: f64,
    /// Env steps a linear schedule holds lambda1 before its decay starts: a run shorter than
    /// this is the constant schedule's.
    pub decay_start: u64,
    /// Env steps over which a linear schedule decays (0: the rest of the run).
    pub decay_steps: u64,
}

impl Default for PofdConfig {
    fn default() -> Self {
        PofdConfig {
            lambda1: 0.1,
            schedule: Schedule::Constant,
            lambda1_floor: 0.0,
            decay_start: 0,
            decay_steps: 0,
        }
    }
}

/// Behavioural cloning on the demonstrations before the first iteration (epochs 0: off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f64,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            epochs: 0,
            minibatch: 64,
            lr: 1e-3,
        }
    }
}

/// What one iteration collects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RolloutConfig {
    /// Steps per env per iteration (SB3's n_steps); the batch is this times the env count.
    pub steps: usize,
}

impl Default for RolloutConfig {
    fn default() -> Self {
        RolloutConfig { steps: 2048 }
    }
}

/// Generalised advantage estimation, for both optimisers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaeConfig {
    pub gamma: f64,
    pub lambda: f64,
    /// Advantages normalised to mean 0 and std 1 over each minibatch (TRPO: the batch).
    pub normalize: bool,
}

impl Default for GaeConfig {
    fn default() -> Self {
        GaeConfig {
            gamma: 0.99,
            lambda: 0.95,
            normalize: true,
        }
    }
}

/// The causal-entropy bonus, the paper's lambda2, for both optimisers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EntropyConfig {
    pub lambda2: f64,
    /// `linear`: the bonus falls to 0 over `decay_steps` env steps (0: the whole run), for a
    /// bonus meant to end with the shaping term (no preset uses it: on HalfCheetah it
    /// measured no better than a constant one).
    pub schedule: Schedule,
    pub decay_steps: u64,
    /// Env steps before which the bonus is 0, and from which a linear one decays: a bonus
    /// for the sparse reward's phase alone, once lambda1's decay has ended.
    pub start: u64,
}

impl Default for EntropyConfig {
    fn default() -> Self {
        EntropyConfig {
            lambda2: 0.0,
            schedule: Schedule::Constant,
            decay_steps: 0,
            start: 0,
        }
    }
}

/// PPO's own update (SB3 defaults, plus learning-rate annealing on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    pub epochs: usize,
    pub minibatch: usize,
    pub clip: f64,
    pub lr: f64,
    /// Linear decay of the learning rate to `lr_floor` over `lr_decay_steps` env steps (0:
    /// the whole run), held at the floor after it.
    pub anneal_lr: bool,
    /// In absolute env steps, so that one preset makes the same first steps at any budget (a
    /// decay over the whole run gives a 10M run's first 3M a higher rate than a 3M run's).
    pub lr_decay_steps: u64,
    pub lr_floor: f64,
    pub vf_coef: f64,
    /// Global gradient-norm clip (TRPO's critic steps clip by it too).
    pub max_grad_norm: f64,
    /// Stops an update's epochs at the first minibatch whose approximate KL from the
    /// rollout's policy passes 1.5 times this (SB3's `target_kl`; 0: never).
    pub target_kl: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            epochs: 10,
            minibatch: 64,
            clip: 0.2,
            lr: 3e-4,
            anneal_lr: true,
            lr_decay_steps: 0,
            lr_floor: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: 0.0,
        }
    }
}

/// Observation and reward normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NormalizeConfig {
    pub obs: bool,
    pub obs_clip: f64,
    /// Scale rewards by the running std of the discounted return (VecNormalize's reward).
    pub reward: bool,
    pub reward_clip: f64,
}

impl Default for NormalizeConfig {
    fn default() -> Self {
        NormalizeConfig {
            obs: true,
            obs_clip: 10.0,
            reward: true,
            reward_clip: 10.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub env: String,
    /// A sparse reward spec ([`SparseSpec`] syntax); trains on it when set.
    pub sparse: Option<String>,
    pub algo: Algo,
    pub optimizer: Optimizer,
    /// Demonstrations ([`DemoSource`] syntax): a `.npz` path, `builtin:NAME` for one shipped
    /// with pofd, `store:ID` for one in a demo store.
    pub demos: Option<String>,
    /// Total env steps.
    pub steps: u64,
    pub seed: u64,
    /// Envs stepped together in one thread.
    pub envs: usize,
    /// burn's backend, for what burn computes: TRPO's surrogate gradient and line search,
    /// cloning, the networks' initialisation (acting, PPO's and D's steps and TRPO's Fisher
    /// products are hand-written).
    pub backend: Backend,
    /// The learner's threads: each minibatch's gradient (PPO's, the critic's) over this many
    /// shards of its rows at once ([`crate::threads`]). Seeded runs repeat exactly for a
    /// given count.
    pub learner_threads: usize,
    /// Checkpoint every K iterations (0: only at the end).
    pub checkpoint_every: usize,
    pub policy: PolicyConfig,
    pub rollout: RolloutConfig,
    pub gae: GaeConfig,
    pub entropy: EntropyConfig,
    /// PPO's own update; TRPO's is `trpo`.
    pub ppo: PpoConfig,
    pub trpo: TrpoConfig,
    pub normalize: NormalizeConfig,
    pub pofd: PofdConfig,
    pub discriminator: DiscriminatorConfig,
    pub bc: BcConfig,
    /// The off-policy methods' replay memory.
    pub replay: ReplayConfig,
    pub dqfd: DqfdConfig,
    pub ddpgfd: DdpgfdConfig,
    pub sac: SacConfig,
    pub rlpd: RlpdConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            env: "CartPole-v1".into(),
            sparse: None,
            algo: Algo::Ppo,
            optimizer: Optimizer::Ppo,
            demos: None,
            steps: 1_000_000,
            seed: 0,
            envs: 1,
            backend: Backend::Flex,
            learner_threads: 1,
            checkpoint_every: 0,
            policy: PolicyConfig::default(),
            rollout: RolloutConfig::default(),
            gae: GaeConfig::default(),
            entropy: EntropyConfig::default(),
            ppo: PpoConfig::default(),
            trpo: TrpoConfig::default(),
            normalize: NormalizeConfig::default(),
            pofd: PofdConfig::default(),
            discriminator: DiscriminatorConfig::default(),
            bc: BcConfig::default(),
            replay: ReplayConfig::default(),
            dqfd: DqfdConfig::default(),
            ddpgfd: DdpgfdConfig::default(),
            sac: SacConfig::default(),
            rlpd: RlpdConfig::default(),
        }
    }
}

/// A [`TrainConfig`] that passed [`TrainConfig::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainParams {
    pub config: TrainConfig,
    pub spec: &'static EnvSpec,
    /// Env steps per iteration.
    pub batch: usize,
    pub iterations: usize,
    /// Entries of the sparse reward's state the critic reads past the observation (0 unless
    /// `policy.critic_reward_state`, and 0 for GAIL, whose reward does not read the sparse one).
    pub reward_state_dim: usize,
    /// The sparse reward, parsed and checked against the env.
    pub sparse: Option<SparseSpec>,
    /// Where the demonstrations come from.
    pub demos: Option<DemoSource>,
}

impl TrainParams {
    /// PPO's learning rate after `env_steps`. An undivided decay spans the env steps the
    /// iterations use (`iterations * batch`, which `steps` may exceed by part of a batch).
    pub fn lr(&self, env_steps: u64) -> f64 {
        let p = &self.config.ppo;
        let schedule = if p.anneal_lr {
            Schedule::Linear
        } else {
            Schedule::Constant
        };
        let decay = Decay {
            start: 0,
            steps: p.lr_decay_steps,
        };
        let used = self.iterations as u64 * self.batch as u64;
        schedule.at(p.lr, p.lr_floor, decay, used, env_steps)
    }

    /// Whether a run at `env_steps` has no whole iteration left within `steps`. Counted in env
    /// steps, not iterations: a run started from another run's checkpoint may come from
    /// iterations of another size.
    pub fn is_spent(&self, env_steps: u64) -> bool {
        env_steps + self.batch as u64 > self.config.steps
    }

    /// The entropy bonus lambda2 after `env_steps`.
    pub fn lambda2(&self, env_steps: u64) -> f64 {
        let c = &self.config;
        let e = &c.entropy;
        if env_steps < e.start {
            return 0.0;
        }
        let decay = Decay {
            start: e.start,
            steps: e.decay_steps,
        };
        e.schedule.at(e.lambda2, 0.0, decay, c.steps, env_steps)
    }
}

impl TrainConfig {
    /// Parses TOML, refusing unknown keys and wrong types with the key named. Files that
    /// use the keys of before the `rollout`, `gae` and `entropy` tables still load.
    pub fn from_toml(text: &str) -> Result<TrainConfig, Error> {
        let bad = |e: &dyn std::fmt::Display| Error::Config(e.to_string());
        let mut table: toml::Table = toml::from_str(text).map_err(|e| bad(&e))?;
        if !migrate_legacy_toml(&mut table)? {
            return toml::from_str(text).map_err(|e| bad(&e));
        }
        // Parsed again from the migrated text, so that errors still name the key and value.
        let migrated = toml::to_string(&table).map_err(|e| bad(&e))?;
        toml::from_str(&migrated).map_err(|e| bad(&e))
    }

    /// The sparse reward spec, parsed and checked against the env (a goal needs an env that
    /// ends at one, progress a forward position, ...).
    pub fn sparse_spec(&self) -> Result<Option<SparseSpec>, Error> {
        let Some(text) = &self.sparse else {
            return Ok(None);
        };
        let spec: SparseSpec = text.parse()?;
        spec.check(pofd_core::env::spec(&self.env)?)?;
        Ok(Some(spec))
    }

    /// Where the demonstrations come from, parsed.
    pub fn demo_source(&self) -> Result<Option<DemoSource>, Error> {
        self.demos.as_deref().map(str::parse).transpose()
    }

    /// Whether training reads demonstrations (a discriminator, behavioural cloning, RLPD).
    pub fn needs_demos(&self) -> bool {
        self.algo.uses_discriminator() || self.bc.epochs > 0 || self.algo == Algo::Rlpd
    }

    pub fn check(self) -> Result<TrainParams, Error> {
        let spec = pofd_core::env::spec(&self.env)?;
        let bad = |msg: String| Err(Error::Config(msg));
        self.policy.check()?;
        if let Some(problem) = self.trpo.problem() {
            return bad(problem);
        }
        let p = &self.ppo;
        if self.envs == 0 || self.envs > 4096 {
            return bad(format!("envs must be in 1..=4096, got {}", self.envs));
        }
        if !(1..=MAX_THREADS).contains(&self.learner_threads) {
            return bad(format!(
                "learner_threads must be in 1..={MAX_THREADS}, got {}",
                self.learner_threads
            ));
        }
        if self.rollout.steps == 0 || p.epochs == 0 || p.minibatch == 0 {
            return bad("rollout.steps, ppo.epochs and ppo.minibatch must be positive".into());
        }
        let batch = self.rollout.steps * self.envs;
        if p.minibatch > batch {
            return bad(format!(
                "ppo.minibatch ({}) is larger than a batch ({} steps x {} envs)",
                p.minibatch, self.rollout.steps, self.envs
            ));
        }
        let positive = [
            ("ppo.clip", p.clip),
            ("ppo.lr", p.lr),
            ("ppo.max_grad_norm", p.max_grad_norm),
            ("normalize.obs_clip", self.normalize.obs_clip),
            ("normalize.reward_clip", self.normalize.reward_clip),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number, got {v}"));
            }
        }
        for (name, v) in [
            ("gae.gamma", self.gae.gamma),
            ("gae.lambda", self.gae.lambda),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        let non_negative = [
            ("entropy.lambda2", self.entropy.lambda2),
            ("ppo.vf_coef", p.vf_coef),
            ("ppo.target_kl", p.target_kl),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a non-negative number, got {v}"));
            }
        }
        let d = &self.pofd;
        if !(d.lambda1.is_finite() && d.lambda1 >= 0.0) {
            return bad(format!(
                "pofd.lambda1 must be a non-negative number, got {}",
                d.lambda1
            ));
        }
        let floors = [
            ("ppo.lr_floor", p.lr_floor, "ppo.lr", p.lr),
            (
                "pofd.lambda1_floor",
                d.lambda1_floor,
                "pofd.lambda1",
                d.lambda1,
            ),
        ];
        for (name, floor, of, top) in floors {
            if !(floor.is_finite() && (0.0..=top).contains(&floor)) {
                return bad(format!("{name} must be in [0, {of} = {top}], got {floor}"));
            }
        }
        if d.schedule == Schedule::Linear && d.decay_steps == 0 && d.decay_start >= self.steps {
            return bad(format!(
                "pofd.decay_start ({}) must be below steps ({}) when pofd.decay_steps is 0 \
                 (the decay would take the rest of a run that ends before it starts)",
                d.decay_start, self.steps
            ));
        }
        if self.algo.uses_discriminator() {
            self.discriminator.check()?;
        }
        if self.bc.epochs > 0
            && (self.bc.minibatch == 0 || !(self.bc.lr.is_finite() && self.bc.lr > 0.0))
        {
            return bad(format!(
                "bc.minibatch must be positive and bc.lr a positive number, got {} and {}",
                self.bc.minibatch, self.bc.lr
            ));
        }
        if self.algo.is_off_policy() {
            let discrete = matches!(spec.action, pofd_core::env::ActionSpec::Discrete { .. });
            let (pretrain, fits) = match self.algo {
                Algo::Dqfd => {
                    self.dqfd.check(&self.replay)?;
                    (
                        "it pre-trains on the demonstration its own way (dqfd.pretrain_steps)",
                        discrete,
                    )
                }
                Algo::Sac | Algo::Rlpd => {
                    let rlpd = (self.algo == Algo::Rlpd).then_some(&self.rlpd);
                    self.sac.check(rlpd, &self.replay)?;
                    ("its actor has no behavioural cloning", !discrete)
                }
                _ => {
                    self.ddpgfd.check(&self.replay)?;
                    (
                        "it pre-trains on the demonstration its own way (ddpgfd.pretrain_steps)",
                        !discrete,
                    )
                }
            };
            if !fits {
                let (needs, has) = match discrete {
                    true => ("continuous", "discrete"),
                    false => ("discrete", "continuous"),
                };
                return bad(format!(
                    "algo {} needs {needs} actions; {} has {has} ones",
                    self.algo, spec.id
                ));
            }
            if self.bc.epochs > 0 {
                return bad(format!(
                    "algo {}: {pretrain}; set bc.epochs = 0 (it is {})",
                    self.algo, self.bc.epochs
                ));
            }
        }
        if self.steps < batch as u64 {
            return bad(format!(
                "steps ({}) is less than one iteration ({batch} env steps)",
                self.steps
            ));
        }
        let sparse = self.sparse_spec()?;
        let demos = self.demo_source()?;
        if self.algo == Algo::Rlpd && demos.is_none() {
            return bad(
                "algo rlpd draws half of every minibatch from a demonstration: give one \
                 (`demos`, or --demos)"
                    .into(),
            );
        }
        let reward_state_dim = if self.policy.critic_reward_state {
            let dim = sparse
                .as_ref()
                .ok_or_else(|| {
                    Error::Config(
                        "policy.critic_reward_state needs a sparse reward (`sparse` in the config)"
                            .into(),
                    )
                })?
                .reward_state_dim();
            if dim == 0 {
                return bad(format!(
                    "policy.critic_reward_state: sparse reward `{}` has no state beyond the \
                     observation (only progress, survival and reach have one)",
                    self.sparse.as_deref().unwrap_or_default()
                ));
            }
            // GAIL's reward is D's alone, a function of what the critic already sees: the
            // state would only be noise to its value network, so the key (a sparse preset's,
            // run with `--algo gail`) does not reach it. The off-policy methods' critics read
            // the observation and action alone (their memory keeps no reward state), so it
            // does not reach them either.
            if self.algo == Algo::Gail || self.algo.is_off_policy() {
                0
            } else {
                dim
            }
        } else {
            0
        };
        let iterations = (self.steps / batch as u64) as usize;
        Ok(TrainParams {
            config: self,
            spec,
            batch,
            iterations,
            reward_state_dim,
            sparse,
            demos,
        })
    }
}

/// TRPO's own settings; the rollout, GAE (with advantage normalisation) and entropy bonus
/// are the `rollout`, `gae` and `entropy` tables', shared with PPO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrpoConfig {
    /// The trust region: the mean KL(old || new) over the batch a step may reach.
    pub max_kl: f64,
    pub cg_iterations: usize,
    /// Added to the Fisher (times the identity) for a well-conditioned solve.
    pub damping: f64,
    pub line_search_steps: usize,
    /// The step shrinks by this factor per line-search try.
    pub backtrack: f64,
    /// Epochs of Adam on the value loss per update.
    pub value_epochs: usize,
    pub value_minibatch: usize,
    pub value_lr: f64,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        // max-KL, CG iterations and damping as in the original TRPO code; the critic's
        // settings are sb3-contrib's (10 epochs, minibatch 128, lr 1e-3).
        TrpoConfig {
            max_kl: 0.01,
            cg_iterations: 10,
            damping: 0.1,
            line_search_steps: 10,
            backtrack: 0.5,
            value_epochs: 10,
            value_minibatch: 128,
            value_lr: 1e-3,
        }
    }
}

impl TrpoConfig {
    /// The first bad setting, named.
    pub fn problem(&self) -> Option<String> {
        for (name, v) in [
            ("trpo.max_kl", self.max_kl),
            ("trpo.value_lr", self.value_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Some(format!("{name} must be a positive number, got {v}"));
            }
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Some(format!(
                "trpo.damping must be a non-negative number, got {}",
                self.damping
            ));
        }
        if !(self.backtrack > 0.0 && self.backtrack < 1.0) {
            return Some(format!(
                "trpo.backtrack must be in (0, 1), got {}",
                self.backtrack
            ));
        }
        if self.cg_iterations == 0 || self.line_search_steps == 0 || self.value_minibatch == 0 {
            return Some(
                "trpo.cg_iterations, trpo.line_search_steps and trpo.value_minibatch must be positive"
                    .into(),
            );
        }
        None
    }
}

/// Keys that moved out of `[ppo]` into tables of their own: (old key in `[ppo]`, new table,
/// new key). Config files and checkpoints written before keep loading.
const MOVED_FROM_PPO: [(&str, &str, &str); 8] = [
    ("rollout_steps", "rollout", "steps"),
    ("gamma", "gae", "gamma"),
    ("gae_lambda", "gae", "lambda"),
    ("normalize_advantage", "gae", "normalize"),
    ("ent_coef", "entropy", "lambda2"),
    ("ent_schedule", "entropy", "schedule"),
    ("ent_decay_steps", "entropy", "decay_steps"),
    ("ent_start", "entropy", "start"),
];

/// Moves the keys of [`MOVED_FROM_PPO`] to their tables (a key given in both places keeps
/// the new table's); says whether there was any.
fn migrate_legacy_keys(config: &mut serde_json::Map<String, serde_json::Value>) -> bool {
    use serde_json::Value;
    let Some(Value::Object(ppo)) = config.get_mut("ppo") else {
        return false;
    };
    let moved: Vec<(&str, &str, Value)> = MOVED_FROM_PPO
        .iter()
        .filter_map(|&(old, table, key)| Some((table, key, ppo.remove(old)?)))
        .collect();
    let any = !moved.is_empty();
    for (table, key, value) in moved {
        if let Value::Object(t) = config
            .entry(table)
            .or_insert_with(|| Value::Object(serde_json::Map::new()))
        {
            t.entry(key).or_insert(value);
        }
    }
    any
}

/// [`migrate_legacy_keys`] on a TOML table (a config file, a preset); says whether any key
/// moved.
pub fn migrate_legacy_toml(config: &mut toml::Table) -> Result<bool, Error> {
    let bad = |e: &dyn std::fmt::Display| Error::Config(e.to_string());
    let serde_json::Value::Object(mut json) =
        serde_json::to_value(&*config).map_err(|e| bad(&e))?
    else {
        return Ok(false);
    };
    if !migrate_legacy_keys(&mut json) {
        return Ok(false);
    }
    *config = serde_json::from_value(serde_json::Value::Object(json)).map_err(|e| bad(&e))?;
    Ok(true)
}

/// [`TrainConfig`]'s serde for configurations stored as JSON (checkpoints), with the keys of
/// before the `rollout`, `gae` and `entropy` tables moved as [`TrainConfig::from_toml`] moves
/// them.
pub fn deserialize_migrating<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<TrainConfig, D::Error> {
    use serde::de::Error as _;
    let mut value = serde_json::Value::deserialize(d)?;
    if let serde_json::Value::Object(map) = &mut value {
        migrate_legacy_keys(map);
    }
    serde_json::from_value(value).map_err(D::Error::custom)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checked(toml: &str) -> TrainParams {
        TrainConfig::from_toml(toml).unwrap().check().unwrap()
    }

    #[test]
    fn toml_overrides_defaults_and_refuses_unknown_keys() {
        let c = TrainConfig::from_toml("env = 'Hopper-v4'\n[ppo]\nlr = 1e-3\n").unwrap();
        assert_eq!(c.env, "Hopper-v4");
        assert_eq!(c.ppo.lr, 1e-3);
        assert_eq!(c.ppo.epochs, 10);
        let err = TrainConfig::from_toml("[ppo]\nlearning_rate = 1e-3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("learning_rate"), "{err}");
        let err = TrainConfig::from_toml("envs = 'four'\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("envs"), "{err}");
    }

    #[test]
    fn check_names_the_bad_value() {
        let mut c = TrainConfig::default();
        c.gae.gamma = 1.5;
        assert!(c.check().unwrap_err().to_string().contains("gae.gamma"));
        let c = TrainConfig {
            env: "Nope-v1".into(),
            ..TrainConfig::default()
        };
        assert!(c.check().unwrap_err().to_string().contains("Nope-v1"));
        let mut c = TrainConfig::default();
        c.ppo.minibatch = 5000;
        assert!(c.check().unwrap_err().to_string().contains("minibatch"));
        let mut c = TrainConfig::default();
        c.ppo.target_kl = -0.01;
        assert!(c.check().unwrap_err().to_string().contains("ppo.target_kl"));
        for threads in [0, MAX_THREADS + 1] {
            let c = TrainConfig {
                learner_threads: threads,
                ..TrainConfig::default()
            };
            let err = c.check().unwrap_err().to_string();
            assert!(
                err.contains("learner_threads") && err.contains("got"),
                "{err}"
            );
        }
        let p = TrainConfig {
            steps: 10_000,
            envs: 2,
            ..TrainConfig::default()
        }
        .check()
        .unwrap();
        assert_eq!((p.batch, p.iterations), (4096, 2));
        let mut c = TrainConfig::default();
        c.pofd.lambda1_floor = 0.5;
        assert!(
            c.check()
                .unwrap_err()
                .to_string()
                .contains("pofd.lambda1_floor")
        );
        let mut c = TrainConfig {
            algo: Algo::Pofd,
            ..TrainConfig::default()
        };
        c.discriminator.lr = 0.0;
        assert!(
            c.check()
                .unwrap_err()
                .to_string()
                .contains("discriminator.lr")
        );
        let err = "dqn".parse::<Algo>().unwrap_err().to_string();
        assert!(err.contains("dqn") && err.contains("gail"), "{err}");
    }

    #[test]
    fn lambda1_follows_its_schedule_and_is_zero_for_ppo() {
        let toml = "algo = 'pofd'\nsteps = 10_000\n[rollout]\nsteps = 1000\n\
                    [pofd]\nlambda1 = 1.0\nschedule = 'linear'\nlambda1_floor = 0.2\n";
        let p = checked(toml);
        assert_eq!(p.lambda1(0), 1.0);
        assert!((p.lambda1(5_000) - 0.6).abs() < 1e-12);
        assert_eq!(p.lambda1(20_000), 0.2);
        let mut c = p.config.clone();
        c.algo = Algo::Gail;
        assert_eq!(c.clone().check().unwrap().lambda1(20_000), 1.0);
        c.algo = Algo::Ppo;
        assert_eq!(c.check().unwrap().lambda1(0), 0.0);
    }

    #[test]
    fn lambda1_holds_until_its_decay_starts() {
        let toml = "algo = 'pofd'\nsteps = 10_000\n[rollout]\nsteps = 1000\n\
                    [pofd]\nlambda1 = 1.0\nschedule = 'linear'\ndecay_start = 4_000\n";
        let p = checked(toml);
        assert_eq!((p.lambda1(0), p.lambda1(4_000)), (1.0, 1.0));
        assert!((p.lambda1(7_000) - 0.5).abs() < 1e-12);
        assert_eq!(p.lambda1(10_000), 0.0);
        let p = checked(&format!("{toml}decay_steps = 2_000\n"));
        assert!((p.lambda1(5_000) - 0.5).abs() < 1e-12);
        assert_eq!(p.lambda1(6_000), 0.0);
        let err = TrainConfig::from_toml(&toml.replace("4_000", "10_000"))
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(err.contains("pofd.decay_start"), "{err}");
    }

    #[test]
    fn lambda2_follows_its_schedule() {
        let toml = "steps = 10_000\n[rollout]\nsteps = 1000\n[entropy]\nlambda2 = 0.01\n";
        let params = |extra: &str| checked(&format!("{toml}{extra}"));
        let p = params("");
        assert_eq!((p.lambda2(0), p.lambda2(10_000)), (0.01, 0.01));
        let p = params("schedule = 'linear'\n");
        assert!((p.lambda2(2_500) - 0.0075).abs() < 1e-12);
        assert_eq!(p.lambda2(10_000), 0.0);
        let p = params("schedule = 'linear'\ndecay_steps = 4_000\n");
        assert!((p.lambda2(2_000) - 0.005).abs() < 1e-12);
        assert_eq!(p.lambda2(6_000), 0.0);
        let p = params("start = 4_000\n");
        assert_eq!((p.lambda2(3_999), p.lambda2(4_000)), (0.0, 0.01));
        let p = params("schedule = 'linear'\nstart = 4_000\n");
        assert!((p.lambda2(7_000) - 0.005).abs() < 1e-12);
        assert_eq!(p.lambda2(10_000), 0.0);
        let err = TrainConfig::from_toml("[entropy]\nschedule = 'cosine'\n").unwrap_err();
        assert!(err.to_string().contains("cosine"), "{err}");
    }

    #[test]
    fn a_demo_source_is_parsed_once_and_says_what_is_missing() {
        let parsed = |s: &str| s.parse::<DemoSource>();
        assert_eq!(
            parsed("builtin:hopper-v4").unwrap(),
            DemoSource::Builtin("hopper-v4".into())
        );
        assert_eq!(
            parsed("store:ab12").unwrap(),
            DemoSource::Store("ab12".into())
        );
        assert_eq!(
            parsed("d/demo.npz").unwrap(),
            DemoSource::File("d/demo.npz".into())
        );
        for text in ["builtin:hopper-v4", "store:ab12", "d/demo.npz"] {
            assert_eq!(parsed(text).unwrap().to_string(), text);
        }
        for (text, needle) in [
            ("builtin:", "needs a name"),
            ("store:", "needs a demonstration id"),
        ] {
            let err = parsed(text).unwrap_err().to_string();
            assert!(err.contains(text) && err.contains(needle), "{err}");
        }
        let params = checked("demos = 'builtin:cartpole-v1'\nsparse = 'survival:200'\n");
        assert_eq!(
            params.demos,
            Some(DemoSource::Builtin("cartpole-v1".into()))
        );
        assert!(params.sparse.is_some());
        let err = TrainConfig::from_toml("env = 'Hopper-v4'\nsparse = 'goal'\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(err.contains("goal") && err.contains("Hopper-v4"), "{err}");
    }

    #[test]
    fn keys_of_before_the_rollout_gae_and_entropy_tables_still_load() {
        let legacy = "[ppo]\nrollout_steps = 64\ngamma = 0.98\ngae_lambda = 0.8\n\
                      normalize_advantage = false\nent_coef = 0.01\nent_schedule = 'linear'\n\
                      ent_decay_steps = 7\nent_start = 5\nepochs = 3\n";
        let c = TrainConfig::from_toml(legacy).unwrap();
        assert_eq!(c.rollout.steps, 64);
        assert_eq!(
            (c.gae.gamma, c.gae.lambda, c.gae.normalize),
            (0.98, 0.8, false)
        );
        let e = &c.entropy;
        assert_eq!(
            (e.lambda2, e.schedule, e.decay_steps, e.start),
            (0.01, Schedule::Linear, 7, 5)
        );
        assert_eq!(c.ppo.epochs, 3);
        // The same as a checkpoint of before stores it (JSON).
        let mut json = serde_json::to_value(TrainConfig::default()).unwrap();
        let ppo = json["ppo"].as_object_mut().unwrap();
        ppo.insert("rollout_steps".into(), 64.into());
        ppo.insert("ent_coef".into(), 0.01.into());
        for table in ["rollout", "gae", "entropy"] {
            json.as_object_mut().unwrap().remove(table);
        }
        let meta = deserialize_migrating(json).unwrap();
        assert_eq!((meta.rollout.steps, meta.entropy.lambda2), (64, 0.01));
        // Both places: the new table's value stands.
        let both = TrainConfig::from_toml("[rollout]\nsteps = 32\n[ppo]\nrollout_steps = 64\n");
        assert_eq!(both.unwrap().rollout.steps, 32);
        // A bad value under an old key is still named.
        let err = TrainConfig::from_toml("[ppo]\nrollout_steps = 'many'\n").unwrap_err();
        assert!(
            err.to_string().contains("steps") && err.to_string().contains("many"),
            "{err}"
        );
    }

    #[test]
    fn lr_anneals_over_its_own_steps_then_holds_its_floor() {
        // 10_500 steps make 10 iterations of 1000: the undivided decay spans 10_000.
        let toml = "steps = 10_500\n[rollout]\nsteps = 1000\n[ppo]\nminibatch = 100\nlr = 1e-3\n";
        let params = |extra: &str| checked(&format!("{toml}{extra}"));
        let p = params("");
        assert_eq!((p.lr(0), p.lr(10_000)), (1e-3, 0.0));
        assert!((p.lr(2_500) - 7.5e-4).abs() < 1e-15);
        let p = params("anneal_lr = false\nlr_floor = 1e-4\n");
        assert_eq!(p.lr(9_000), 1e-3);
        let p = params("lr_decay_steps = 4_000\nlr_floor = 1e-4\n");
        assert!((p.lr(2_000) - 5.5e-4).abs() < 1e-15);
        assert_eq!((p.lr(4_000), p.lr(9_000)), (1e-4, 1e-4));
        let mut c = params("").config;
        c.ppo.lr_floor = 2e-3;
        let err = c.check().unwrap_err().to_string();
        assert!(err.contains("ppo.lr_floor"), "{err}");
    }

    #[test]
    fn the_critic_reads_the_reward_state_only_of_a_sparse_reward_that_has_one() {
        let with = |sparse: &str| {
            let sparse = if sparse.is_empty() {
                String::new()
            } else {
                format!("sparse = '{sparse}'\n")
            };
            TrainConfig::from_toml(&format!(
                "env = 'Hopper-v4'\n{sparse}[policy]\ncritic_reward_state = true\n"
            ))
            .unwrap()
            .check()
        };
        assert_eq!(with("progress:1").unwrap().reward_state_dim, 1);
        assert_eq!(
            checked("env = 'Hopper-v4'\nsparse = 'progress:1'\n").reward_state_dim,
            0
        );
        let err = with("").unwrap_err().to_string();
        assert!(err.contains("needs a sparse reward"), "{err}");
        let err = with("threshold:3:0.5").unwrap_err().to_string();
        assert!(err.contains("no state beyond"), "{err}");
        let err = with("progres:1").unwrap_err().to_string();
        assert!(err.contains("progres:1"), "{err}");
        let mut gail = TrainConfig::from_toml(
            "env = 'Hopper-v4'\nsparse = 'progress:1'\n[policy]\ncritic_reward_state = true\n",
        )
        .unwrap();
        gail.algo = Algo::Gail;
        gail.demos = Some("builtin:hopper-v4".into());
        assert_eq!(gail.clone().check().unwrap().reward_state_dim, 0);
        // hopper-sparse's key run with --algo ddpgfd: its critic reads no reward state.
        let ddpgfd = TrainConfig {
            algo: Algo::Ddpgfd,
            ..gail
        };
        assert_eq!(ddpgfd.check().unwrap().reward_state_dim, 0);
    }
}
