//! `pofd bench learner`: how many env steps a second the learner can absorb per preset and
//! thread count, fed recorded chunks as fast as it takes them, and the actor count at which
//! it saturates.

use pofd_core::stats::median_range;
use pofd_core::threads::MAX_THREADS;
use pofd_lab::bench::{RecordedRun, random_demo};
use pofd_learner::presets;

#[derive(clap::Args)]
pub struct LearnerBenchArgs {
    /// Presets to measure (comma-separated or repeated).
    #[arg(long = "preset", value_delimiter = ',', default_value = "hopper")]
    presets: Vec<String>,
    /// The learner's thread counts to time (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Recorded iterations each row updates on per round (after one untimed warm-up).
    #[arg(long, default_value_t = 8)]
    iterations: usize,
    /// Rounds: each times every row once, in turn; medians and spreads are over rounds.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
    /// No progress line: only the table (or the JSON) and errors.
    #[arg(long)]
    quiet: bool,
}

pub fn learner_bench(args: &LearnerBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.iterations > 0, "--iterations must be at least 1");
    anyhow::ensure!(args.rounds > 0, "--rounds must be at least 1");
    if let Some(t) = args.threads.iter().find(|t| !(1..=MAX_THREADS).contains(t)) {
        anyhow::bail!("--threads must each be in 1..={MAX_THREADS}, got {t}");
    }
    let mut runs = Vec::new();
    for preset in &args.presets {
        let config = presets::layered(Some(preset), None)?;
        let demo = match config.needs_demos() {
            true => Some(match pofd_lab::demos::load(&config, None)? {
                Some(d) => d,
                None => random_demo(&config.env)?,
            }),
            false => None,
        };
        if !args.quiet {
            eprintln!(
                "bench learner: recording {} iterations of {preset}",
                args.iterations + 1
            );
        }
        runs.push((
            preset,
            RecordedRun::record(&config, demo.as_ref(), args.iterations)?,
        ));
    }
    // Every (preset, threads) row once a round, in turn, so a busy moment of the machine
    // lands on all rows of a round alike.
    let rows = (args.rounds * runs.len() * args.threads.len()) as u64;
    let mut ticker =
        pofd_core::progress::Ticker::new("bench learner", "rows timed", rows, args.quiet);
    let mut seconds = vec![vec![Vec::new(); args.threads.len()]; runs.len()];
    for _ in 0..args.rounds {
        for ((_, run), per_threads) in runs.iter().zip(&mut seconds) {
            for (&threads, times) in args.threads.iter().zip(per_threads.iter_mut()) {
                times.push(run.update_seconds(threads)?);
                ticker.advance(1);
            }
        }
    }
    drop(ticker);
    let one = args.threads.iter().position(|&t| t == 1);
    if !args.json {
        println!(
            "recorded chunks fed to a fresh learner as fast as it takes them; {} rounds of {} \
             iterations, rows interleaved; medians (lowest-highest); one actor = the \
             recording's rollouts (its envs and inference, one thread)",
            args.rounds, args.iterations
        );
        println!(
            "{:<22} {:>7} {:>12} {:>24} {:>20} {:>11} {:>10}",
            "preset",
            "threads",
            "update ms",
            "absorbs env steps/s",
            "vs 1 thread",
            "one actor",
            "actors"
        );
    }
    let mut unsteady = Vec::new();
    for ((preset, run), per_threads) in runs.iter().zip(&seconds) {
        let steps = run.steps() as f64;
        for (&threads, times) in args.threads.iter().zip(per_threads) {
            let rates: Vec<f64> = times.iter().map(|s| steps / s).collect();
            let (rate, lo, hi) = median_range(&rates);
            let (update_s, _, _) = median_range(times);
            let ratio = one.filter(|_| threads != 1).map(|o| {
                let r: Vec<f64> = per_threads[o]
                    .iter()
                    .zip(times)
                    .map(|(b, t)| b / t)
                    .collect();
                median_range(&r)
            });
            if let Some((r, rlo, rhi)) = ratio
                && rhi - rlo > 0.05 * r
            {
                unsteady.push(format!("{preset} at {threads} threads"));
            }
            let ms = 1e3 * update_s / args.iterations as f64;
            let actors = rate / run.actor_steps_per_s;
            if args.json {
                let row = serde_json::json!({
                    "preset": preset, "threads": threads, "iterations": args.iterations,
                    "rounds": args.rounds, "update_ms_per_iteration": ms,
                    "absorbable_steps_per_s": rate, "absorbable_steps_per_s_min": lo,
                    "absorbable_steps_per_s_max": hi,
                    "ratio_to_one_thread": ratio.map(|r| r.0),
                    "ratio_to_one_thread_min": ratio.map(|r| r.1),
                    "ratio_to_one_thread_max": ratio.map(|r| r.2),
                    "one_actor_steps_per_s": run.actor_steps_per_s,
                    "actors_at_saturation": actors,
                });
                println!("{row}");
            } else {
                println!(
                    "{:<22} {threads:>7} {ms:>12.1} {:>24} {:>20} {:>11.0} {actors:>10.2}",
                    preset,
                    format!("{rate:.0} ({lo:.0}-{hi:.0})"),
                    ratio.map_or_else(
                        || "-".into(),
                        |(r, lo, hi)| format!("{r:.3} ({lo:.3}-{hi:.3})")
                    ),
                    run.actor_steps_per_s,
                );
            }
        }
    }
    if !args.json && !unsteady.is_empty() {
        println!(
            "the ratio to 1 thread moved more than 5% between rounds for {}: the machine was \
             busy; trust it only with more --rounds",
            unsteady.join(", ")
        );
    }
    Ok(())
}
