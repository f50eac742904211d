//! Presets: training configurations embedded in the library (`learner/presets/*.toml`), and
//! a configuration resolved in layers: the defaults, then a preset, then a config file.

use std::path::Path;

use crate::config::{Algo, TrainConfig, migrate_legacy_toml};
use crate::error::Error;

macro_rules! presets {
    ($($name:literal),* $(,)?) => {
        /// (name, TOML text)
        pub const PRESETS: &[(&str, &str)] =
            &[$(($name, include_str!(concat!("../presets/", $name, ".toml")))),*];
    };
}

presets!(
    "cartpole",
    "cartpole-sparse",
    "halfcheetah",
    "halfcheetah-sparse",
    "hopper",
    "hopper-sparse",
    "humanoid",
    "humanoid-sparse",
    "inverteddoublependulum",
    "inverteddoublependulum-sparse",
    "mountaincar",
    "mountaincar-sparse",
    "reacher",
    "reacher-sparse",
    "walker2d",
    "walker2d-sparse",
);

/// A preset's TOML text.
pub fn preset(name: &str) -> Result<&'static str, Error> {
    PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| {
            let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
            Error::Config(format!(
                "unknown preset `{name}`; valid presets: {}",
                names.join(", ")
            ))
        })
}

/// A preset's configuration.
pub fn preset_config(name: &str) -> Result<TrainConfig, Error> {
    TrainConfig::from_toml(preset(name)?)
}

/// Every preset with its configuration, in name order.
pub fn all() -> Result<Vec<(&'static str, TrainConfig)>, Error> {
    PRESETS
        .iter()
        .map(|(name, text)| Ok((*name, TrainConfig::from_toml(text)?)))
        .collect()
}

/// The preset tuned for `env`: its sparse-reward one (POfD) when `sparse`, else its dense
/// PPO one (what `pofd expert` starts from), if it has one.
pub fn tuned_for(env: &str, sparse: bool) -> Option<&'static str> {
    PRESETS.iter().find_map(|(name, text)| {
        let c = TrainConfig::from_toml(text).ok()?;
        let fits = if sparse {
            c.sparse.is_some()
        } else {
            c.sparse.is_none() && c.algo == Algo::Ppo
        };
        (c.env == env && fits).then_some(*name)
    })
}

/// The defaults, then the preset `preset`, then the config file `file`, key by key (a
/// file's `ppo.rollout_steps` of before overrides a preset's `rollout.steps`: both are read
/// in today's layout first).
pub fn layered(preset_name: Option<&str>, file: Option<&Path>) -> Result<TrainConfig, Error> {
    let text = preset_name.map(preset).transpose()?.unwrap_or("");
    let Some(path) = file else {
        return TrainConfig::from_toml(text).map_err(|e| within("preset", e));
    };
    let user = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        what: "cannot read config".into(),
        reason: e.to_string(),
    })?;
    let named = |e: toml::de::Error| Error::Config(format!("{}: {e}", path.display()));
    // The file read alone first: what is wrong with it is said at its own lines, not at
    // those of the merged text.
    TrainConfig::from_toml(&user).map_err(|e| within(&format!("config {}", path.display()), e))?;
    let mut base: toml::Table =
        toml::from_str(text).map_err(|e| within("preset", Error::Config(e.to_string())))?;
    let mut over: toml::Table = toml::from_str(&user).map_err(named)?;
    migrate_legacy_toml(&mut base)?;
    migrate_legacy_toml(&mut over)?;
    merge(&mut base, over);
    let merged = toml::to_string(&base).map_err(|e| Error::Config(e.to_string()))?;
    TrainConfig::from_toml(&merged).map_err(|e| within(&format!("config {}", path.display()), e))
}

fn within(what: &str, inner: Error) -> Error {
    Error::In {
        what: what.into(),
        inner: Box::new(inner),
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_checks() {
        for (name, config) in all().unwrap() {
            config.check().unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn a_file_overrides_the_preset_key_by_key_in_either_layout() {
        let dir = std::env::temp_dir().join(format!("pofd-presets-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("over.toml");
        std::fs::write(&file, "seed = 7\n[ppo]\nrollout_steps = 64\n").unwrap();
        let base = preset_config("hopper-sparse").unwrap();
        let c = layered(Some("hopper-sparse"), Some(&file)).unwrap();
        assert_eq!((c.seed, c.rollout.steps), (7, 64));
        assert_eq!((c.env.as_str(), c.sparse), (base.env.as_str(), base.sparse));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn each_env_with_presets_has_a_tuned_dense_and_sparse_one() {
        assert_eq!(tuned_for("CartPole-v1", false), Some("cartpole"));
        assert_eq!(tuned_for("CartPole-v1", true), Some("cartpole-sparse"));
        assert_eq!(tuned_for("Hopper-v4", true), Some("hopper-sparse"));
        assert_eq!(tuned_for("Swimmer-v4", false), None);
    }

    #[test]
    fn a_bad_value_in_a_file_is_reported_at_the_file_s_own_line() {
        let dir = std::env::temp_dir().join(format!("pofd-presets-line-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("bad.toml");
        std::fs::write(&file, "seed = 3\n\n[ppo]\nepochs = \"ten\"\n").unwrap();
        let e = layered(Some("hopper-sparse"), Some(&file))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("line 4"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_unknown_preset_names_the_valid_ones() {
        let e = preset("hoper").unwrap_err().to_string();
        assert!(e.contains("`hoper`") && e.contains("hopper-sparse"), "{e}");
    }
}
