//! Presets: TOML training configurations embedded in the binary.

/// (name, TOML text)
pub const PRESETS: [(&str, &str); 16] = [
    ("cartpole", include_str!("../presets/cartpole.toml")),
    (
        "cartpole-sparse",
        include_str!("../presets/cartpole-sparse.toml"),
    ),
    ("halfcheetah", include_str!("../presets/halfcheetah.toml")),
    (
        "halfcheetah-sparse",
        include_str!("../presets/halfcheetah-sparse.toml"),
    ),
    ("hopper", include_str!("../presets/hopper.toml")),
    (
        "hopper-sparse",
        include_str!("../presets/hopper-sparse.toml"),
    ),
    ("humanoid", include_str!("../presets/humanoid.toml")),
    (
        "humanoid-sparse",
        include_str!("../presets/humanoid-sparse.toml"),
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
    ("walker2d", include_str!("../presets/walker2d.toml")),
    (
        "walker2d-sparse",
        include_str!("../presets/walker2d-sparse.toml"),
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

/// `pofd presets`: one line per preset (name, env, algo, sparse reward, steps), in columns.
pub fn list() -> anyhow::Result<()> {
    let configs = PRESETS
        .iter()
        .map(|(name, text)| Ok((*name, pofd_learner::TrainConfig::from_toml(text)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let name_width = configs.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    let env_width = configs.iter().map(|(_, c)| c.env.len()).max().unwrap_or(0);
    for (name, c) in &configs {
        println!(
            "{name:<name_width$}  {:<env_width$}  {:<5} {:<16} {} steps",
            c.env,
            c.algo,
            c.sparse.as_deref().unwrap_or("dense"),
            c.steps
        );
    }
    Ok(())
}
