//! Presets: TOML training configurations embedded in the binary.

/// (name, TOML text)
pub const PRESETS: [(&str, &str); 10] = [
    ("cartpole", include_str!("../presets/cartpole.toml")),
    (
        "cartpole-sparse",
        include_str!("../presets/cartpole-sparse.toml"),
    ),
    ("hopper", include_str!("../presets/hopper.toml")),
    (
        "hopper-sparse",
        include_str!("../presets/hopper-sparse.toml"),
    ),
    (
        "inverteddoublependulum",
        include_str!("../presets/inverteddoublependulum.toml"),
    ),
    (
        "inverteddoublependulum-sparse",
        include_str!("../presets/inverteddoublependulum-sparse.toml"),
    ),
    ("mountaincar", include_str!("../presets/mountaincar.toml")),
    (
        "mountaincar-sparse",
        include_str!("../presets/mountaincar-sparse.toml"),
    ),
    ("reacher", include_str!("../presets/reacher.toml")),
    (
        "reacher-sparse",
        include_str!("../presets/reacher-sparse.toml"),
    ),
];

/// The dense-reward preset for an env, if there is one (what `pofd expert` starts from).
pub fn dense_for(env: &str) -> Option<&'static str> {
    PRESETS.iter().find_map(|(name, text)| {
        let c = pofd_learner::TrainConfig::from_toml(text).ok()?;
        (c.env == env && c.sparse.is_none() && c.algo == pofd_learner::config::Algo::Ppo)
            .then_some(*name)
    })
}

pub fn preset(name: &str) -> anyhow::Result<&'static str> {
    PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| {
            let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
            anyhow::anyhow!(
                "unknown preset `{name}`; valid presets: {}",
                names.join(", ")
            )
        })
}

/// `pofd presets`: one line per preset (name, env, algo, sparse reward, steps).
pub fn list() -> anyhow::Result<()> {
    for (name, text) in PRESETS {
        let c = pofd_learner::TrainConfig::from_toml(text)?;
        println!(
            "{name:<20} {:<16} {:<5} {:<14} {} steps",
            c.env,
            format!("{:?}", c.algo).to_lowercase(),
            c.sparse.as_deref().unwrap_or("dense"),
            c.steps
        );
    }
    Ok(())
}
