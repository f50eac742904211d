//! `pofd envs`: the environment registry as a table or JSON.

use pofd_actor::SparseSpec;
use pofd_core::env::ENV_SPECS;
use pofd_core::{EnvSpec, Termination};

#[derive(clap::Args)]
pub struct EnvsArgs {
    /// Print one JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

fn termination(spec: &EnvSpec) -> &'static str {
    match spec.termination {
        Termination::Never => "never",
        Termination::Failure => "on failure",
        Termination::Goal => "at the goal",
    }
}

fn paper_sparse(spec: &EnvSpec) -> String {
    SparseSpec::paper_default(spec.id).map_or_else(|| "-".to_string(), |s| s.to_string())
}

pub fn run(args: &EnvsArgs) -> anyhow::Result<()> {
    if args.json {
        let rows: Vec<_> = ENV_SPECS
            .iter()
            .map(|s| {
                serde_json::json!({
                    "id": s.id,
                    "obs_dim": s.obs_dim,
                    "action_space": s.action_space().to_string(),
                    "max_episode_steps": s.max_episode_steps,
                    "dt": s.dt,
                    "terminates": termination(s),
                    "paper_sparse": SparseSpec::paper_default(s.id).map(|x| x.to_string()),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "{:<27} {:>4}  {:<22} {:>5} {:>6}  {:<12} paper sparse",
        "env", "obs", "actions", "steps", "dt", "terminates"
    );
    for s in &ENV_SPECS {
        println!(
            "{:<27} {:>4}  {:<22} {:>5} {:>6}  {:<12} {}",
            s.id,
            s.obs_dim,
            s.action_space().to_string(),
            s.max_episode_steps,
            s.dt.map_or_else(|| "-".to_string(), |d| d.to_string()),
            termination(s),
            paper_sparse(s)
        );
    }
    // Which of the two MuJoCo builds (Debian's, the wheel's) the loader found.
    println!("\nthe MuJoCo envs run on {}", pofd_actor::mujoco::library());
    Ok(())
}
