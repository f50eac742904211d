//! `pofd bench store`: puts and gets against a real store on loopback, one client, durable
//! commits.

use std::path::Path;
use std::time::Instant;

use crate::{Error, client};

/// (operation, seconds for all `reps`, bytes of one payload) for demonstration puts and gets
/// (1,000-step Hopper) and checkpoint puts and gets (1 MiB), against a store in `dir`.
pub async fn measure(dir: &Path, reps: usize) -> Result<[(&'static str, f64, f64); 4], Error> {
    let io = |e: std::io::Error| Error::Transport(e.to_string());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(io)?;
    let url = format!("http://{}", listener.local_addr().map_err(io)?);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let data = dir.to_path_buf();
    let server = tokio::spawn(async move {
        crate::server::serve(listener, &data, Default::default(), async {
            stopped.await.ok();
        })
        .await
    });
    let mut c = client::connect(&pofd_proto::remote::Remote::new(url.clone())).await?;
    let steps = 1000;
    let demo = |k: usize| pofd_core::demo::Demonstration {
        env_id: "Hopper-v4".into(),
        source: "bench".into(),
        obs_dim: 11,
        action_dim: 3,
        discrete: false,
        obs: (0..steps * 11)
            .map(|i| ((i + k) % 1000) as f32 * 1e-3)
            .collect(),
        actions: vec![0.1; steps * 3],
        rewards: Some(vec![1.0; steps]),
        episode_lengths: vec![steps],
        episode_returns: Some(vec![steps as f64]),
        sparse_returns: None,
    };
    let demo_bytes = pofd_proto::convert::encode_demo(&demo(0)).len() as f64;
    let demos: Vec<_> = (0..reps).map(demo).collect();
    let t = Instant::now();
    let mut ids = Vec::new();
    for d in &demos {
        ids.push(
            client::put_demo(&mut c, d)
                .await?
                .info
                .unwrap_or_default()
                .id,
        );
    }
    let put_demo_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for id in &ids {
        client::get_demo(&mut c, id).await?;
    }
    let get_demo_s = t.elapsed().as_secs_f64();
    let ckpt = vec![7u8; 1 << 20];
    let t = Instant::now();
    for v in 0..reps as u64 {
        let info = pofd_proto::v1::CheckpointInfo {
            run_id: "bench".into(),
            version: v,
            env_id: "Hopper-v4".into(),
            ..Default::default()
        };
        let mut payload = ckpt.clone();
        payload[0] = v as u8;
        payload[1] = (v >> 8) as u8;
        client::put_checkpoint(&mut c, info, payload).await?;
    }
    let put_ckpt_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for v in 0..reps as u64 {
        client::get_checkpoint(&mut c, "bench", Some(v)).await?;
    }
    let get_ckpt_s = t.elapsed().as_secs_f64();
    stop.send(()).ok();
    server
        .await
        .map_err(|e| Error::Transport(e.to_string()))??;
    Ok([
        ("put demo (1,000-step Hopper)", put_demo_s, demo_bytes),
        ("get demo (1,000-step Hopper)", get_demo_s, demo_bytes),
        ("put checkpoint (1 MiB)", put_ckpt_s, (1 << 20) as f64),
        ("get checkpoint (1 MiB)", get_ckpt_s, (1 << 20) as f64),
    ])
}
