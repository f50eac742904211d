//! `pofd bench up`: the distributed run against the in-process trainer, in one run.
//!
//! - Whole runs as real processes: `pofd train` (one process: an actor thread and the
//!   learner over in-process channels) and `pofd up` with 1 and 2 actors over iceoryx2, same
//!   config and steps, and the learner with one actor over gRPC on loopback; env steps per
//!   second of wall time, and the peak RSS (VmHWM) of the learner and of each actor.
//! - The physics limit: the bare `mj_step` loop of the env on this machine, times the cores.
//! - The transports alone: send then receive one chunk of the config's size, over shared
//!   memory and in-process, in one thread (the CPU cost, no wake-up), and over gRPC on
//!   loopback (one network hop each), in us per chunk and MB/s.

use std::path::Path;

use anyhow::Context;
use pofd_lab::bench::{Timed, time_process};
use pofd_transport::bench::{grpc_round_trip, round_trip};

use crate::config::{ConfigArgs, resolve_config};

#[derive(clap::Args)]
pub struct UpBenchArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Actor counts of `pofd up` to time.
    #[arg(long, default_value = "1,2", value_delimiter = ',')]
    actors: Vec<usize>,
    /// Chunks per transport measurement.
    #[arg(long, default_value_t = 2000)]
    chunks: usize,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

/// us per chunk and MB/s of each transport.
struct Transports {
    chunk_bytes: usize,
    shm: (f64, f64),
    inproc: (f64, f64),
    grpc: (f64, f64),
}

pub fn run(args: &UpBenchArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config, false)?;
    config.clone().check()?;
    let spec = pofd_core::env::spec(&config.env)?;
    let dir = std::env::temp_dir().join(format!("pofd-bench-up-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, toml::to_string(&config)?)?;
    let rows = whole_runs(&dir, &config_path, &args.actors)?;
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let bare = pofd_actor::bench::bench_env(
        spec,
        &pofd_actor::bench::BenchParams {
            envs: vec![spec.id.to_string()],
            steps: None,
            rounds: 3,
            seed: 0,
        },
    )?
    .bare_steps_per_s;
    let chunk_bytes = pofd_core::wire::encoded_len(
        config.rollout.steps,
        config.envs,
        spec.obs_dim,
        spec.action_dim(),
    );
    let transports = transports(chunk_bytes, args.chunks)?;
    std::fs::remove_dir_all(&dir).ok();
    let steps = config.steps as f64;
    let base = steps / rows[0].1.wall_s;
    let limit = bare.map(|b| b * cores as f64);
    let t = &transports;
    if args.json {
        for (name, timed) in &rows {
            let rate = steps / timed.wall_s;
            let rss: std::collections::BTreeMap<_, _> = timed.peak_rss.iter().cloned().collect();
            println!(
                "{}",
                serde_json::json!({
                    "run": name, "env": spec.id, "steps": config.steps, "wall_s": timed.wall_s,
                    "env_steps_per_s": rate, "vs_train": rate / base,
                    "of_physics_limit": limit.map(|l| rate / l), "peak_rss_mib": rss,
                })
            );
        }
        println!(
            "{}",
            serde_json::json!({
                "transport": {"chunk_bytes": t.chunk_bytes, "shm_us_per_chunk": t.shm.0,
                "shm_mb_per_s": t.shm.1, "inproc_us_per_chunk": t.inproc.0,
                "inproc_mb_per_s": t.inproc.1, "grpc_us_per_chunk": t.grpc.0,
                "grpc_mb_per_s": t.grpc.1},
                "bare_mj_step_per_s": bare, "cores": cores,
            })
        );
        return Ok(());
    }
    println!(
        "{} ({} steps, {} envs, rollout {}), whole runs as processes, same run:",
        spec.id, config.steps, config.envs, config.rollout.steps
    );
    println!(
        "{:<20} {:>8} {:>12} {:>9} {:>12}  peak RSS MiB",
        "run", "wall s", "env steps/s", "vs train", "of limit"
    );
    for (name, timed) in &rows {
        let rate = steps / timed.wall_s;
        let rss: Vec<String> = timed
            .peak_rss
            .iter()
            .map(|(r, m)| format!("{r} {m:.0}"))
            .collect();
        println!(
            "{name:<20} {:>8.1} {:>12.0} {:>9.3} {:>12}  {}",
            timed.wall_s,
            rate,
            rate / base,
            limit.map_or("-".into(), |l| format!("{:.3}", rate / l)),
            rss.join(", ")
        );
    }
    if let (Some(b), Some(l)) = (bare, limit) {
        println!("physics limit: bare mj_step loop {b:.0} steps/s x {cores} cores = {l:.0}");
    }
    println!(
        "transport, send + receive of one {}-byte chunk in one thread, {} chunks:",
        t.chunk_bytes, args.chunks
    );
    for (name, (us, mb)) in [
        ("shared memory", t.shm),
        ("in-process", t.inproc),
        ("gRPC loopback", t.grpc),
    ] {
        println!("  {name:<14} {us:>8.1} us/chunk {mb:>9.0} MB/s");
    }
    Ok(())
}

/// `pofd train`, `pofd up` with each actor count, and the learner with one gRPC actor,
/// each run to the end as processes of this binary on the config at `config_path`.
fn whole_runs(
    dir: &Path,
    config_path: &Path,
    actors: &[usize],
) -> anyhow::Result<Vec<(String, Timed)>> {
    let exe = std::env::current_exe().context("cannot find this program's path")?;
    let s = |x: &str| x.to_string();
    let common = [
        s("--config"),
        config_path.display().to_string(),
        s("--quiet"),
    ];
    let free_ports = [
        s("--store-listen"),
        s("127.0.0.1:0"),
        s("--policy-listen"),
        s("127.0.0.1:0"),
    ];
    let out_of = |name: &str| [s("--out"), dir.join(name).display().to_string()];
    let mut rows = Vec::new();
    let train = [&[s("train")][..], &common, &out_of("train")].concat();
    rows.push((s("train (in-process)"), time_process(&exe, &train, None)?));
    for &n in actors {
        let run = format!("bench-up-{}-{n}", std::process::id());
        let up = [
            &[s("up"), s("--actors"), n.to_string(), s("--run"), run][..],
            &free_ports,
            &common,
            &out_of(&format!("up{n}")),
        ]
        .concat();
        let name = format!("up, {n} actor{}", if n == 1 { "" } else { "s" });
        rows.push((name, time_process(&exe, &up, None)?));
    }
    // The learner alone, its one actor over gRPC on loopback.
    let grpc_run = format!("bench-up-{}-grpc", std::process::id());
    let grpc_dir = dir.join("up-grpc");
    let up = [
        &[s("up"), s("--actors"), s("0"), s("--run"), grpc_run.clone()][..],
        &free_ports,
        &common,
        &[s("--out"), grpc_dir.display().to_string()],
    ]
    .concat();
    let actor = [
        &[
            s("actor"),
            s("--run"),
            grpc_run,
            s("--transport"),
            s("grpc"),
        ][..],
        &[s("--config"), config_path.display().to_string()],
    ]
    .concat();
    let timed = time_process(&exe, &up, Some((&actor, &grpc_dir)))?;
    rows.push((s("up, 1 gRPC actor"), timed));
    Ok(rows)
}

/// One chunk of `chunk_bytes` sent and received `n` times over each transport.
fn transports(chunk_bytes: usize, n: usize) -> anyhow::Result<Transports> {
    let run = format!("bench-transport-{}", std::process::id());
    pofd_transport::shm::remove_stale()?;
    let mut shm_rx = pofd_transport::shm::ShmChunkRx::open(&run)?;
    let mut shm_tx = pofd_transport::shm::ShmChunkTx::open(&run, 0, chunk_bytes)?;
    let shm = round_trip(&mut shm_tx, &mut shm_rx, chunk_bytes, n).context("shared memory")?;
    let (mut in_tx, mut in_rx) = pofd_transport::inproc::chunk_channel(16);
    let inproc = round_trip(&mut in_tx, &mut in_rx, chunk_bytes, n).context("in-process")?;
    let grpc = grpc_round_trip(&run, chunk_bytes, n).context("gRPC")?;
    Ok(Transports {
        chunk_bytes,
        shm,
        inproc,
        grpc,
    })
}
