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
use pofd_transport::bench::{LoopbackTls, grpc_round_trip, round_trip};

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
    /// Rounds: each runs every row once, in turn, with the physics limit; medians and
    /// spreads are over rounds.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
    /// No progress line: only the table (or the JSON) and errors.
    #[arg(long)]
    quiet: bool,
}

/// us per chunk and MB/s of each transport.
struct Transports {
    chunk_bytes: usize,
    shm: (f64, f64),
    inproc: (f64, f64),
    grpc: (f64, f64),
    grpc_tls: (f64, f64),
}

impl Transports {
    /// Each transport's name and (us per chunk, MB/s), in the tables' order.
    fn rows(&self) -> [(&'static str, (f64, f64)); 4] {
        [
            ("shared memory", self.shm),
            ("in-process", self.inproc),
            ("gRPC loopback", self.grpc),
            ("gRPC + TLS", self.grpc_tls),
        ]
    }
}

/// The bare `mj_step` loop of the env on one core (None for envs without MuJoCo).
fn bare_rate(spec: &'static pofd_core::EnvSpec) -> anyhow::Result<Option<f64>> {
    let params = pofd_actor::bench::BenchParams {
        envs: vec![spec.id.to_string()],
        steps: None,
        rounds: 1,
        seed: 0,
    };
    Ok(pofd_actor::bench::bench_env(spec, &params)?.bare_steps_per_s)
}

/// The median of `xs` with their lowest and highest, as the table prints it.
fn spread(xs: &[f64], digits: usize) -> String {
    let (m, lo, hi) = pofd_core::stats::median_range(xs);
    if xs.len() == 1 {
        return format!("{m:.digits$}");
    }
    format!("{m:.digits$} ({lo:.digits$}-{hi:.digits$})")
}

pub fn run(args: &UpBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.rounds > 0, "--rounds must be at least 1");
    let config = resolve_config(&args.config, false)?;
    config.clone().check()?;
    let spec = pofd_core::env::spec(&config.env)?;
    let dir = std::env::temp_dir().join(format!("pofd-bench-up-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, toml::to_string(&config)?)?;
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    // Rounds of every whole run in turn, with the physics limit measured in each round
    // beside what it divides.
    let mut rounds = Vec::new();
    // Per round: the in-process run, each actor count, the gRPC actor.
    let runs = (args.rounds * (2 + args.actors.len())) as u64;
    let mut ticker = pofd_core::progress::Ticker::new("bench up", "runs timed", runs, args.quiet);
    for r in 0..args.rounds {
        let limit = bare_rate(spec)?.map(|b| b * cores as f64);
        let round_dir = dir.join(format!("round{r}"));
        let timed = whole_runs(&round_dir, &config_path, &args.actors, &mut ticker)?;
        rounds.push((timed, limit));
    }
    drop(ticker);
    let chunk_bytes = pofd_core::wire::encoded_len(
        config.rollout.steps,
        config.envs,
        spec.obs_dim,
        spec.action_dim(),
    );
    let t = transports(chunk_bytes, args.chunks)?;
    std::fs::remove_dir_all(&dir).ok();
    let steps = config.steps as f64;
    let names: Vec<String> = rounds[0].0.iter().map(|(n, _)| n.clone()).collect();
    let of_round = |i: usize, f: &dyn Fn(f64, f64, Option<f64>) -> Option<f64>| -> Vec<f64> {
        rounds
            .iter()
            .filter_map(|(rows, limit)| {
                let rate = steps / rows[i].1.wall_s;
                f(rate, steps / rows[0].1.wall_s, *limit)
            })
            .collect()
    };
    let peak_rss = |i: usize| {
        let mut peak: std::collections::BTreeMap<String, f64> = Default::default();
        for (rows, _) in &rounds {
            for (role, mib) in &rows[i].1.peak_rss {
                let m = peak.entry(role.clone()).or_insert(0.0);
                *m = m.max(*mib);
            }
        }
        peak
    };
    if args.json {
        for (i, name) in names.iter().enumerate() {
            let rates = of_round(i, &|rate, _, _| Some(rate));
            let vs_train = of_round(i, &|rate, base, _| Some(rate / base));
            let of_limit = of_round(i, &|rate, _, limit| limit.map(|l| rate / l));
            let median =
                |v: &Vec<f64>| (!v.is_empty()).then(|| pofd_core::stats::median(v.clone()));
            println!(
                "{}",
                serde_json::json!({
                    "run": name, "env": spec.id, "steps": config.steps, "rounds": args.rounds,
                    "env_steps_per_s": median(&rates), "env_steps_per_s_rounds": rates,
                    "vs_train": median(&vs_train), "vs_train_rounds": vs_train,
                    "of_physics_limit": median(&of_limit), "of_physics_limit_rounds": of_limit,
                    "peak_rss_mib": peak_rss(i),
                })
            );
        }
        println!(
            "{}",
            serde_json::json!({
                "transport": {"chunk_bytes": t.chunk_bytes, "shm_us_per_chunk": t.shm.0,
                "shm_mb_per_s": t.shm.1, "inproc_us_per_chunk": t.inproc.0,
                "inproc_mb_per_s": t.inproc.1, "grpc_us_per_chunk": t.grpc.0,
                "grpc_mb_per_s": t.grpc.1, "grpc_tls_us_per_chunk": t.grpc_tls.0,
                "grpc_tls_mb_per_s": t.grpc_tls.1},
                "physics_limit_rounds": rounds.iter().map(|(_, l)| *l).collect::<Vec<_>>(),
                "cores": cores,
            })
        );
        return Ok(());
    }
    println!(
        "{} ({} steps, {} envs, rollout {}), whole runs as processes, {} round(s) of every run \
         in turn; medians (lowest-highest):",
        spec.id, config.steps, config.envs, config.rollout.steps, args.rounds
    );
    println!(
        "{:<20} {:>22} {:>20} {:>20}  peak RSS MiB",
        "run", "env steps/s", "vs train", "of limit"
    );
    for (i, name) in names.iter().enumerate() {
        let of_limit = of_round(i, &|rate, _, limit| limit.map(|l| rate / l));
        let rss: Vec<String> = peak_rss(i)
            .iter()
            .map(|(r, m)| format!("{r} {m:.0}"))
            .collect();
        println!(
            "{name:<20} {:>22} {:>20} {:>20}  {}",
            spread(&of_round(i, &|rate, _, _| Some(rate)), 0),
            spread(&of_round(i, &|rate, base, _| Some(rate / base)), 3),
            if of_limit.is_empty() {
                "-".into()
            } else {
                spread(&of_limit, 3)
            },
            rss.join(", ")
        );
    }
    let limits: Vec<f64> = rounds.iter().filter_map(|(_, l)| *l).collect();
    if !limits.is_empty() {
        println!(
            "physics limit: the bare mj_step loop x {cores} cores, measured in each round: {}",
            spread(&limits, 0)
        );
    }
    println!(
        "transport, send + receive of one {}-byte chunk in one thread, {} chunks:",
        t.chunk_bytes, args.chunks
    );
    for (name, (us, mb)) in t.rows() {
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
    ticker: &mut pofd_core::progress::Ticker,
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
    ticker.advance(1);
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
        ticker.advance(1);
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
    ticker.advance(1);
    rows.push((s("up, 1 gRPC actor"), timed));
    Ok(rows)
}

#[derive(clap::Args)]
pub struct TransportBenchArgs {
    /// Bytes of the chunk (default: a hopper-sparse chunk, 2,048 steps of one env).
    #[arg(long)]
    chunk_bytes: Option<usize>,
    /// Chunks per measurement.
    #[arg(long, default_value_t = 2000)]
    chunks: usize,
    /// Rounds: each measures every transport once, in turn; medians and ranges are over
    /// rounds.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
}

/// `pofd bench transport`: medians and ranges over interleaved rounds.
pub fn transport_bench(args: &TransportBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rounds >= 1 && args.chunks >= 1,
        "--rounds and --chunks: at least 1"
    );
    let chunk_bytes = args
        .chunk_bytes
        .unwrap_or_else(|| pofd_core::wire::encoded_len(2048, 1, 11, 3));
    let rounds: Vec<Transports> = (0..args.rounds)
        .map(|_| transports(chunk_bytes, args.chunks))
        .collect::<anyhow::Result<_>>()?;
    println!(
        "transport, send + receive of one {chunk_bytes}-byte chunk in one thread, {} chunks, \
         median [range] of {} rounds:",
        args.chunks, args.rounds
    );
    for (i, (name, _)) in rounds[0].rows().into_iter().enumerate() {
        let us: Vec<f64> = rounds.iter().map(|t| t.rows()[i].1.0).collect();
        let mb: Vec<f64> = rounds.iter().map(|t| t.rows()[i].1.1).collect();
        let (u, u_lo, u_hi) = pofd_core::stats::median_range(&us);
        let (m, m_lo, m_hi) = pofd_core::stats::median_range(&mb);
        println!(
            "  {name:<14} {u:>8.1} us/chunk [{u_lo:.1}-{u_hi:.1}] {m:>7.0} MB/s [{m_lo:.0}-{m_hi:.0}]"
        );
    }
    Ok(())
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
    let grpc = grpc_round_trip(&run, chunk_bytes, n, None).context("gRPC")?;
    // TLS with a throwaway development CA, as `pofd certs` makes one.
    let certs = std::env::temp_dir().join(format!("{run}-tls"));
    pofd_proto::tls::issue(&pofd_proto::tls::Issue {
        ca_dir: &certs.join("ca"),
        out: &certs,
        name: "bench",
        hosts: &[],
        days: 1,
    })?;
    let dir = pofd_proto::tls::TlsDir::load(&certs)?;
    let server = pofd_proto::tls::ServerTls {
        dir: dir.clone(),
        mutual: true,
    };
    let tls = LoopbackTls {
        server: &server,
        client: &dir,
    };
    let grpc_tls = grpc_round_trip(&run, chunk_bytes, n, Some(tls)).context("gRPC + TLS")?;
    std::fs::remove_dir_all(&certs).ok();
    Ok(Transports {
        chunk_bytes,
        shm,
        inproc,
        grpc,
        grpc_tls,
    })
}
