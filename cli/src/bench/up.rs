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

use anyhow::Context;
use pofd_lab::bench::time_process;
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

pub fn run(args: &UpBenchArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config, false)?;
    config.clone().check()?;
    let exe = std::env::current_exe().context("cannot find this program's path")?;
    let spec = pofd_core::env::spec(&config.env)?;
    let dir = std::env::temp_dir().join(format!("pofd-bench-up-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, toml::to_string(&config)?)?;
    let s = |x: &str| x.to_string();
    let common = [
        s("--config"),
        config_path.display().to_string(),
        s("--quiet"),
    ];
    let out_of = |name: &str| [s("--out"), dir.join(name).display().to_string()];

    let mut rows = Vec::new();
    let train = time_process(
        &exe,
        &[&[s("train")][..], &common, &out_of("train")].concat(),
        None,
    )?;
    rows.push(("train (in-process)".to_string(), train));
    for &n in &args.actors {
        let up = [
            &[
                s("up"),
                s("--actors"),
                n.to_string(),
                s("--run"),
                format!("bench-up-{}-{n}", std::process::id()),
            ][..],
            &[
                s("--store-listen"),
                s("127.0.0.1:0"),
                s("--policy-listen"),
                s("127.0.0.1:0"),
            ],
            &common,
            &out_of(&format!("up{n}")),
        ]
        .concat();
        rows.push((
            format!("up, {n} actor{}", if n == 1 { "" } else { "s" }),
            time_process(&exe, &up, None)?,
        ));
    }
    // The learner alone, its one actor over gRPC on loopback.
    let grpc_run = format!("bench-up-{}-grpc", std::process::id());
    let grpc_dir = dir.join("up-grpc");
    let up = [
        &[s("up"), s("--actors"), s("0"), s("--run"), grpc_run.clone()][..],
        &[
            s("--store-listen"),
            s("127.0.0.1:0"),
            s("--policy-listen"),
            s("127.0.0.1:0"),
        ],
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
    rows.push((
        "up, 1 gRPC actor".into(),
        time_process(&exe, &up, Some((&actor, &grpc_dir)))?,
    ));
    let steps = config.steps as f64;
    let base = steps / rows[0].1.wall_s;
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
    let limit = bare.map(|b| b * cores as f64);

    let chunk_bytes = pofd_core::wire::encoded_len(
        config.rollout.steps,
        config.envs,
        spec.obs_dim,
        spec.action_dim(),
    );
    let run = format!("bench-transport-{}", std::process::id());
    pofd_transport::shm::remove_stale()?;
    let mut shm_rx = pofd_transport::shm::ShmChunkRx::open(&run)?;
    let mut shm_tx = pofd_transport::shm::ShmChunkTx::open(&run, 0, chunk_bytes)?;
    let shm =
        round_trip(&mut shm_tx, &mut shm_rx, chunk_bytes, args.chunks).context("shared memory")?;
    let (mut in_tx, mut in_rx) = pofd_transport::inproc::chunk_channel(16);
    let inproc =
        round_trip(&mut in_tx, &mut in_rx, chunk_bytes, args.chunks).context("in-process")?;
    let grpc = grpc_round_trip(&run, chunk_bytes, args.chunks).context("gRPC")?;
    std::fs::remove_dir_all(&dir).ok();

    if args.json {
        for (name, t) in &rows {
            let rate = steps / t.wall_s;
            println!(
                "{}",
                serde_json::json!({
                    "run": name, "env": spec.id, "steps": config.steps, "wall_s": t.wall_s,
                    "env_steps_per_s": rate, "vs_train": rate / base,
                    "of_physics_limit": limit.map(|l| rate / l),
                    "peak_rss_mib": t.peak_rss.iter().map(|(r, m)| (r.clone(), *m)).collect::<std::collections::BTreeMap<_, _>>(),
                })
            );
        }
        println!(
            "{}",
            serde_json::json!({
                "transport": {"chunk_bytes": chunk_bytes, "shm_us_per_chunk": shm.0, "shm_mb_per_s": shm.1,
                "inproc_us_per_chunk": inproc.0, "inproc_mb_per_s": inproc.1,
                "grpc_us_per_chunk": grpc.0, "grpc_mb_per_s": grpc.1},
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
    for (name, t) in &rows {
        let rate = steps / t.wall_s;
        let rss: Vec<String> = t
            .peak_rss
            .iter()
            .map(|(r, m)| format!("{r} {m:.0}"))
            .collect();
        println!(
            "{name:<20} {:>8.1} {:>12.0} {:>9.3} {:>12}  {}",
            t.wall_s,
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
        "transport, send + receive of one {chunk_bytes}-byte chunk in one thread, {} chunks:",
        args.chunks
    );
    println!(
        "  shared memory  {:>8.1} us/chunk {:>9.0} MB/s",
        shm.0, shm.1
    );
    println!(
        "  in-process     {:>8.1} us/chunk {:>9.0} MB/s",
        inproc.0, inproc.1
    );
    println!(
        "  gRPC loopback  {:>8.1} us/chunk {:>9.0} MB/s",
        grpc.0, grpc.1
    );
    Ok(())
}
