//! Crash safety of the demo store, with real processes: a writer streams puts while the
//! server is killed with SIGKILL at random moments, 50 times. After every restart each
//! acknowledged put must be readable and intact, and everything listed must be whole.

use std::process::{Child, Command};
use std::time::Duration;

use pofd_core::demo::Demonstration;
use pofd_demo_store::client;
use pofd_proto::convert::content_hash;
use pofd_proto::convert::encode_demo;
use pofd_proto::remote::Remote;
use pofd_proto::v1 as pb;
use rand::{Rng, SeedableRng};

/// A store that keeps every checkpoint: each acknowledged one must still be there.
fn spawn_server(dir: &std::path::Path) -> (Child, String) {
    pofd_e2e::spawn_store(dir, &["--keep-checkpoints", "0"])
}

fn demo(n: u32, steps: usize) -> Demonstration {
    let v = |i: usize| ((i as u32 ^ n).wrapping_mul(2654435761) % 2000) as f32 / 1000.0 - 1.0;
    Demonstration {
        env_id: "Hopper-v4".into(),
        source: format!("crash writer #{n}"),
        obs_dim: 11,
        action_dim: 3,
        discrete: false,
        obs: (0..steps * 11).map(v).collect(),
        actions: (0..steps * 3).map(|i| v(i + 1)).collect(),
        rewards: None,
        episode_lengths: vec![steps],
        episode_returns: Some(vec![n as f64]),
        sparse_returns: None,
    }
}

enum Acked {
    Demo(String, Box<Demonstration>),
    Checkpoint(u64, Vec<u8>),
}

async fn verify(url: &str, acked: &[Acked]) {
    let mut c = client::connect(&Remote::new(url))
        .await
        .expect("restarted server answers");
    for a in acked {
        match a {
            Acked::Demo(id, d) => {
                let (_, got) = client::get_demo(&mut c, id)
                    .await
                    .unwrap_or_else(|e| panic!("acknowledged demo {id} lost: {e}"));
                assert_eq!(&got, d.as_ref(), "demo {id} changed");
            }
            Acked::Checkpoint(v, data) => {
                let (_, got) = client::get_checkpoint(&mut c, "crash", Some(*v))
                    .await
                    .unwrap_or_else(|e| panic!("acknowledged checkpoint {v} lost: {e}"));
                assert_eq!(&got, data, "checkpoint {v} changed");
            }
        }
    }
    // Everything listed is whole: its payload matches the hash it was committed with.
    let listed = c
        .list_demos(pb::ListDemosRequest::default())
        .await
        .unwrap()
        .into_inner()
        .demos;
    for info in listed {
        let (_, got) = client::get_demo(&mut c, &info.id).await.unwrap();
        assert_eq!(
            content_hash(&encode_demo(&got)),
            info.content_hash,
            "partial demo {} visible",
            info.id
        );
    }
    let ckpts = c
        .list_checkpoints(pb::ListCheckpointsRequest::default())
        .await
        .unwrap()
        .into_inner()
        .checkpoints;
    for info in ckpts {
        let (_, data) = client::get_checkpoint(&mut c, &info.run_id, Some(info.version))
            .await
            .unwrap();
        assert_eq!(
            content_hash(&data),
            info.content_hash,
            "partial checkpoint {} visible",
            info.version
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn acknowledged_puts_survive_50_sigkills() {
    let dir = std::env::temp_dir().join(format!("pofd-crash-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    let mut acked: Vec<Acked> = Vec::new();
    let mut next = 0u32;
    let kills = 50;
    for _ in 0..kills {
        let (mut server, url) = spawn_server(&dir);
        verify(&url, &acked).await;
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let start = next;
        let sizes: Vec<usize> = (0..10_000).map(|_| rng.random_range(10..4000)).collect();
        let writer = tokio::spawn(async move {
            let Ok(mut c) = client::connect(&Remote::new(url.clone())).await else {
                return start;
            };
            let mut n = start;
            loop {
                n += 1;
                let steps = sizes[(n - start) as usize % sizes.len()];
                let result = if n.is_multiple_of(3) {
                    let data: Vec<u8> = (0..steps * 300).map(|i| (i as u32 ^ n) as u8).collect();
                    let info = pb::CheckpointInfo {
                        run_id: "crash".into(),
                        version: n as u64,
                        env_id: "Hopper-v4".into(),
                        ..Default::default()
                    };
                    client::put_checkpoint(&mut c, info, data.clone())
                        .await
                        .map(|_| Acked::Checkpoint(n as u64, data))
                } else {
                    let d = demo(n, steps);
                    client::put_demo(&mut c, &d)
                        .await
                        .map(|r| Acked::Demo(r.info.unwrap().id, Box::new(d)))
                };
                match result {
                    Ok(a) => {
                        if tx.send(a).is_err() {
                            return n;
                        }
                    }
                    Err(_) => return n,
                }
            }
        });
        tokio::time::sleep(Duration::from_millis(rng.random_range(20..250))).await;
        server.kill().expect("SIGKILL"); // Child::kill sends SIGKILL on Unix
        server.wait().unwrap();
        next = writer.await.unwrap();
        while let Ok(a) = rx.try_recv() {
            acked.push(a);
        }
    }
    let (mut server, url) = spawn_server(&dir);
    verify(&url, &acked).await;
    server.kill().ok();
    server.wait().ok();
    println!(
        "{kills} SIGKILLs, {} acknowledged puts, all intact",
        acked.len()
    );
    assert!(
        acked.len() > kills,
        "the writer got puts through between kills"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_the_write_in_flight() {
    let dir = std::env::temp_dir().join(format!("pofd-sigterm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (mut server, url) = spawn_server(&dir);
    let mut c = client::connect(&Remote::new(url.clone())).await.unwrap();
    let payload: Vec<u8> = (0..(48u32 << 20)).map(|i| (i % 249) as u8).collect();
    let expected = payload.clone();
    let put = tokio::spawn(async move {
        let info = pb::CheckpointInfo {
            run_id: "term".into(),
            version: 1,
            env_id: "Hopper-v4".into(),
            ..Default::default()
        };
        client::put_checkpoint(&mut c, info, payload).await
    });
    tokio::time::sleep(Duration::from_millis(30)).await;
    let pid = server.id().to_string();
    let term = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(term.success());
    let acked = put.await.unwrap();
    let status = server.wait().unwrap();
    assert!(status.success(), "graceful exit, got {status:?}");
    // Either the put was in flight and finished, or SIGTERM came first and it was refused;
    // an acknowledged put must be there after the restart.
    let (mut server, url) = spawn_server(&dir);
    let mut c = client::connect(&Remote::new(url.clone())).await.unwrap();
    match acked {
        Ok(_) => assert_eq!(
            client::get_checkpoint(&mut c, "term", Some(1))
                .await
                .unwrap()
                .1,
            expected
        ),
        Err(e) => println!("put refused before it started: {e}"),
    }
    server.kill().ok();
    server.wait().ok();
    std::fs::remove_dir_all(&dir).ok();
}
