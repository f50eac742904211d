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
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use pofd_transport::{ChunkRx, ChunkTx};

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

/// One timed run of a process tree.
struct Timed {
    wall_s: f64,
    /// Peak RSS in MiB by role (`learner`, `actor`, `train`), the largest of its processes.
    peak_rss: Vec<(String, f64)>,
}

fn vm_hwm_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn children(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let list = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        for child in list
            .split_whitespace()
            .filter_map(|c| c.parse::<u32>().ok())
        {
            let cmd = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
            let role = String::from_utf8_lossy(&cmd)
                .split('\0')
                .nth(1)
                .unwrap_or("")
                .to_string();
            out.push((child, role));
        }
    }
    out
}

/// Runs `pofd ARGS` to the end, sampling the peak RSS of it and its children. With a
/// companion (`pofd actor --transport grpc ...` args, and the run directory whose
/// endpoints.json gives the learner's URL), starts it once the learner is up and stops it at
/// the end.
fn time_process(args: &[String], companion: Option<(&[String], &Path)>) -> anyhow::Result<Timed> {
    let start = Instant::now();
    let mut child = Command::new(std::env::current_exe()?)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let me = child.id();
    let mut remote = None;
    let mut peak: Vec<(String, f64)> = Vec::new();
    let mut note = |role: &str, mib: f64| match peak.iter_mut().find(|(r, _)| r == role) {
        Some((_, m)) => *m = m.max(mib),
        None => peak.push((role.to_string(), mib)),
    };
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if let Some(m) = vm_hwm_mib(me) {
            note(&args[0], m);
        }
        if let (None, Some((actor, dir))) = (&remote, companion)
            && let Ok(text) = std::fs::read_to_string(dir.join("endpoints.json"))
            && let Ok(e) = serde_json::from_str::<serde_json::Value>(&text)
            && let Some(url) = e["policy"].as_str()
        {
            let spawned = Command::new(std::env::current_exe()?)
                .args(actor)
                .args(["--learner", url])
                .stderr(Stdio::null())
                .spawn()?;
            remote = Some(spawned);
        }
        if let Some(m) = remote.as_ref().and_then(|r| vm_hwm_mib(r.id())) {
            note("grpc actor", m);
        }
        for (pid, role) in children(me) {
            if let Some(m) = vm_hwm_mib(pid) {
                note(&role, m);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(mut r) = remote {
        r.kill()?;
        r.wait()?;
    }
    if !status.success() {
        let mut err = String::new();
        use std::io::Read;
        child.stderr.take().map(|mut e| e.read_to_string(&mut err));
        anyhow::bail!("pofd {} failed: {err}", args.join(" "));
    }
    Ok(Timed {
        wall_s,
        peak_rss: peak,
    })
}

/// us per chunk and MB/s of sending then receiving `n` chunks of `bytes` bytes.
fn transport_cost(
    tx: &mut dyn ChunkTx,
    rx: &mut dyn ChunkRx,
    bytes: usize,
    n: usize,
) -> anyhow::Result<(f64, f64)> {
    let payload: Vec<u8> = (0..bytes).map(|i| i as u8).collect();
    // Until the subscriber is connected, iceoryx2 drops samples.
    let deadline = Instant::now() + Duration::from_secs(5);
    while tx.send(&payload)? == 0 {
        anyhow::ensure!(Instant::now() < deadline, "no receiver connected");
        std::thread::sleep(Duration::from_millis(5));
    }
    rx.recv(Duration::from_millis(100), &mut |_| {})?;
    let mut received = 0usize;
    let start = Instant::now();
    for _ in 0..n {
        tx.send(&payload)?;
        rx.recv(Duration::from_millis(100), &mut |b| {
            received += usize::from(b.len() == bytes);
        })?;
    }
    let s = start.elapsed().as_secs_f64();
    anyhow::ensure!(received == n, "received {received} of {n} chunks");
    Ok((1e6 * s / n as f64, (bytes * n) as f64 / s / 1e6))
}

/// The same over the learner's ActorService on loopback (one hop through HTTP/2 per chunk).
fn grpc_transport_cost(run: &str, bytes: usize, n: usize) -> anyhow::Result<(f64, f64)> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let (service, mut rx, _weights) =
        pofd_transport::grpc::actor_service(run, Default::default(), 16);
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let url = format!("http://{}", listener.local_addr()?);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    runtime.spawn(
        tonic::transport::Server::builder()
            .add_service(service)
            .serve_with_incoming_shutdown(
                tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
                async {
                    let _ = stopped.await;
                },
            ),
    );
    let mut tx = pofd_transport::grpc::GrpcChunkTx::connect(&url, None)?;
    let cost = transport_cost(&mut tx, &mut rx, bytes, n);
    drop(tx);
    let _ = stop.send(());
    runtime.shutdown_background();
    cost
}

pub fn run(args: &UpBenchArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config)?;
    config.clone().check()?;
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
            time_process(&up, None)?,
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
        time_process(&up, Some((&actor, &grpc_dir)))?,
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
    let shm = transport_cost(&mut shm_tx, &mut shm_rx, chunk_bytes, args.chunks)
        .context("shared memory")?;
    let (mut in_tx, mut in_rx) = pofd_transport::inproc::chunk_channel(16);
    let inproc =
        transport_cost(&mut in_tx, &mut in_rx, chunk_bytes, args.chunks).context("in-process")?;
    let grpc = grpc_transport_cost(&run, chunk_bytes, args.chunks).context("gRPC")?;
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
