//! `pofd bench ...`: benchmark tables.

use pofd_actor::bench::{BenchParams, BenchRow, bench_env};

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Single-thread env steps/s against a bare mj_step loop on the same model.
    Envs(EnvBenchArgs),
}

#[derive(clap::Args)]
pub struct EnvBenchArgs {
    /// Env id to measure (repeat for several); all envs when omitted.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// Env steps per timed run (default: about a second of work per env).
    #[arg(long)]
    steps: Option<usize>,
    /// Timed runs per side; the median is reported.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

fn print_row(row: &BenchRow, json: bool) {
    if json {
        let line = serde_json::json!({
            "env": row.env,
            "steps": row.steps,
            "resets": row.resets,
            "env_steps_per_s": row.env_steps_per_s,
            "bare_steps_per_s": row.bare_steps_per_s,
            "ratio": row.ratio(),
        });
        println!("{line}");
        return;
    }
    let bare = row
        .bare_steps_per_s
        .map_or_else(|| "-".to_string(), |b| format!("{b:.0}"));
    let ratio = row
        .ratio()
        .map_or_else(|| "-".to_string(), |r| format!("{r:.3}"));
    println!(
        "{:<27} {:>8} {:>7} {:>12.0} {:>12} {:>7}",
        row.env, row.steps, row.resets, row.env_steps_per_s, bare, ratio
    );
}

pub fn run(cmd: &BenchCommand) -> anyhow::Result<()> {
    let BenchCommand::Envs(args) = cmd;
    anyhow::ensure!(args.rounds > 0, "--rounds must be at least 1");
    anyhow::ensure!(args.steps != Some(0), "--steps must be at least 1");
    let params = BenchParams {
        envs: args.envs.clone(),
        steps: args.steps,
        rounds: args.rounds,
        seed: args.seed,
    };
    let specs = params.specs()?;
    if !args.json {
        println!(
            "single thread, median of {} rounds; bare = mj_step x frame_skip on the same model, \
             same actions and resets",
            args.rounds
        );
        println!(
            "{:<27} {:>8} {:>7} {:>12} {:>12} {:>7}",
            "env", "steps", "resets", "env steps/s", "bare steps/s", "ratio"
        );
    }
    // Rows are printed as they finish: the whole table takes a while.
    for spec in specs {
        print_row(&bench_env(spec, &params)?, args.json);
    }
    Ok(())
}
