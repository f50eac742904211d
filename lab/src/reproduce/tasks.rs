//! Table 1 as typed data: each env's sparse reward, presets, demonstration band and the
//! paper's numbers; the methods compared.

use pofd_actor::record::ReturnBand;

use crate::error::{Error, Result};

/// Which configuration every run of a reproduction takes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Setting {
    /// Today's presets, with what they add to the paper.
    #[default]
    Pofd,
    /// The paper's setting as docs/METHOD.md describes it, on each sparse preset's network,
    /// gamma and budget: TRPO, a constant lambda1 (the preset's starting value, or the
    /// task's `paper_lambda1`), a critic reading the observation alone, no entropy bonus; its
    /// expert is the same on the dense reward (a fair expert, where the pofd setting's is
    /// the tuned dense preset).
    Paper,
}

impl Setting {
    /// The `--setting` spelling.
    pub fn name(self) -> &'static str {
        match self {
            Setting::Pofd => "pofd",
            Setting::Paper => "paper",
        }
    }

    pub(super) fn named(name: &str) -> Option<Setting> {
        [Setting::Pofd, Setting::Paper]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// One row of the paper's Table 1 and how this project reproduces it.
pub(super) struct Task {
    /// The directory name and the `--env` spelling.
    pub(super) key: &'static str,
    pub(super) env: &'static str,
    /// Dense PPO: the expert column, and the demonstrator (stopped early).
    pub(super) dense_preset: &'static str,
    /// The sparse-reward POfD preset; ppo-sparse and gail are its other algos.
    pub(super) sparse_preset: &'static str,
    /// The demonstrator stops once its recent mean dense return reaches this.
    pub(super) demonstrator_stop: f64,
    /// The most env steps the demonstrator may take to get there (default: its dense
    /// preset's budget).
    pub(super) demonstrator_budget: Option<u64>,
    /// The recorded demonstration's dense return lies here (about the paper's demo column,
    /// never above its expert).
    pub(super) demo_band: ReturnBand,
    /// Episodes in the demonstration (the paper: one; Reacher 15).
    pub(super) demo_episodes: usize,
    /// The paper's demonstration, expert and POfD columns, as printed.
    pub(super) paper: [&'static str; 3],
    /// Reacher is reported on its sparse return.
    pub(super) report_sparse: bool,
    /// POfD's constant lambda1 in the paper's setting, where the sparse preset's (its
    /// schedule's start) would not do; the paper sweeps 0.01-1 and gives no value per env.
    pub(super) paper_lambda1: Option<f64>,
}

pub(super) const TASKS: [Task; 8] = [
    Task {
        key: "cartpole",
        env: "CartPole-v1",
        dense_preset: "cartpole",
        sparse_preset: "cartpole-sparse",
        demonstrator_stop: 45.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 40.0,
            high: 55.0,
        },
        demo_episodes: 1,
        paper: ["49", "500", "500 +- 0"],
        report_sparse: false,
        paper_lambda1: None,
    },
    Task {
        key: "mountaincar",
        env: "MountainCar-v0",
        dense_preset: "mountaincar",
        sparse_preset: "mountaincar-sparse",
        demonstrator_stop: -165.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: -170.0,
            high: -160.0,
        },
        demo_episodes: 1,
        paper: ["-165.0", "-98.75", "-98.35 +- 9.35"],
        report_sparse: false,
        // At 0.1 the occupancy term, -log D > 0 on every step, outweighs the +1 that
        // ends the episode: every seed kept away from the flag (docs/RESULTS.md).
        paper_lambda1: Some(0.01),
    },
    Task {
        key: "hopper",
        env: "Hopper-v4",
        dense_preset: "hopper",
        sparse_preset: "hopper-sparse",
        demonstrator_stop: 800.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 700.0,
            high: 900.0,
        },
        demo_episodes: 1,
        paper: ["793.86", "3571.38", "3652.23 +- 263.62"],
        report_sparse: false,
        paper_lambda1: None,
    },
    Task {
        key: "inverteddoublependulum",
        env: "InvertedDoublePendulum-v4",
        dense_preset: "inverteddoublependulum",
        sparse_preset: "inverteddoublependulum-sparse",
        demonstrator_stop: 520.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 450.0,
            high: 600.0,
        },
        demo_episodes: 1,
        paper: ["520.23", "8399.86", "9116.08 +- 1290.74"],
        report_sparse: false,
        paper_lambda1: None,
    },
    Task {
        key: "reacher",
        env: "Reacher-v4",
        dense_preset: "reacher",
        sparse_preset: "reacher-sparse",
        demonstrator_stop: -5.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: -6.0,
            high: -3.0,
        },
        demo_episodes: 15,
        paper: ["0.73", "0.75", "0.86 +- 0.34"],
        report_sparse: true,
        paper_lambda1: None,
    },
    Task {
        key: "halfcheetah",
        env: "HalfCheetah-v4",
        dense_preset: "halfcheetah",
        sparse_preset: "halfcheetah-sparse",
        demonstrator_stop: 1828.0,
        // With the SB3 settings the preset had, dense PPO reached 1828 at about 1M steps, on
        // either side of the 1M budget; with Zoo's it gets there in about 75k.
        demonstrator_budget: None,
        // HalfCheetah learns fast and its episodes are 1000 steps, so the stop window then
        // in use (the last 100 episodes, now 10) lagged the policy: one demonstrator stopped
        // at 555k steps with episodes mostly 2000-2500 and none in 1780:1880 in 200 tries.
        demo_band: ReturnBand {
            low: 1600.0,
            high: 2000.0,
        },
        demo_episodes: 1,
        paper: ["1827.77", "4463.46", "4771.15 +- 646.96"],
        report_sparse: false,
        paper_lambda1: None,
    },
    Task {
        key: "walker2d",
        env: "Walker2d-v4",
        dense_preset: "walker2d",
        sparse_preset: "walker2d-sparse",
        demonstrator_stop: 1701.0,
        // It may need more than the dense preset's 1M (the builtin demonstration was made with 3M).
        demonstrator_budget: Some(3_000_000),
        demo_band: ReturnBand {
            low: 1600.0,
            high: 1800.0,
        },
        demo_episodes: 1,
        paper: ["1701.13", "6717.08", "7687.47 +- 394.97"],
        report_sparse: false,
        paper_lambda1: None,
    },
    Task {
        key: "humanoid",
        env: "Humanoid-v4",
        dense_preset: "humanoid",
        sparse_preset: "humanoid-sparse",
        demonstrator_stop: 2800.0,
        // The humanoid preset's mean training return is 830 at its 1M and 2292 at 3M (seed
        // 0, the demonstrator's), so it gets 3M, as Walker2d's: it stopped at 2.65M and
        // recorded a 2666 episode. Had it ended short of 2800, its last policy would still
        // sample the band (7 tries gave a 2896 episode at 3M).
        demonstrator_budget: Some(3_000_000),
        demo_band: ReturnBand {
            low: 2600.0,
            high: 2900.0,
        },
        demo_episodes: 1,
        paper: ["2800.05", "9575.40", "9823.43 +- 2015.48"],
        report_sparse: false,
        paper_lambda1: None,
    },
];

/// A column of the table: how one run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Method {
    /// Dense-reward training to the budget: the paper's expert column.
    Expert,
    PpoSparse,
    Gail,
    Pofd,
    /// The paper's off-policy baseline for discrete actions (its envs only).
    Dqfd,
    /// The paper's off-policy baseline for continuous actions (its envs only).
    Ddpgfd,
    /// Beyond the paper: SAC (Haarnoja et al. 2018) on the sparse reward, no demonstration.
    Sac,
    /// Beyond the paper: RLPD (Ball et al. 2023), SAC with the demonstration.
    Rlpd,
}

impl Method {
    pub const ALL: [Method; 8] = [
        Method::Expert,
        Method::PpoSparse,
        Method::Gail,
        Method::Pofd,
        Method::Dqfd,
        Method::Ddpgfd,
        Method::Sac,
        Method::Rlpd,
    ];

    /// The method [`Method::name`] spells so.
    pub(super) fn named(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            Method::Expert => "expert",
            Method::PpoSparse => "ppo-sparse",
            Method::Gail => "gail",
            Method::Pofd => "pofd",
            Method::Dqfd => "dqfd",
            Method::Ddpgfd => "ddpgfd",
            Method::Sac => "sac",
            Method::Rlpd => "rlpd",
        }
    }

    /// Whether the method runs on `task`'s env: DQfD needs discrete actions, DDPGfD
    /// continuous ones (as in the paper, each is the baseline of its kind of env), and so
    /// do SAC and RLPD.
    pub(super) fn fits(self, task: &Task) -> bool {
        let discrete = pofd_core::env::spec(task.env)
            .is_ok_and(|s| matches!(s.action, pofd_core::ActionSpec::Discrete { .. }));
        match self {
            Method::Dqfd => discrete,
            Method::Ddpgfd | Method::Sac | Method::Rlpd => !discrete,
            _ => true,
        }
    }
}

impl Task {
    /// The task of a key (`hopper`) or an env id (`Hopper-v4`).
    pub(super) fn named(name: &str) -> Option<&'static Task> {
        TASKS.iter().find(|t| t.key == name || t.env == name)
    }
}

pub(super) fn select_tasks(spec: &str) -> Result<Vec<&'static Task>> {
    if spec == "all" {
        return Ok(TASKS.iter().collect());
    }
    spec.split(',')
        .map(|name| {
            Task::named(name).ok_or_else(|| {
                let known: Vec<&str> = TASKS.iter().map(|t| t.key).collect();
                Error::Invalid(format!(
                    "--env `{name}`: no reproduction task for it yet; available: {}, all",
                    known.join(", ")
                ))
            })
        })
        .collect()
}
