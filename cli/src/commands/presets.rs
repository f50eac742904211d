//! `pofd presets`: one line per embedded preset (name, env, algo, sparse reward, steps).

pub fn list() -> anyhow::Result<()> {
    let configs = pofd_learner::presets::all()?;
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
