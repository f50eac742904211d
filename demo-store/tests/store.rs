//! The demo store against a real gRPC server on 127.0.0.1:0.

use pofd_core::demo::Demonstration;
use pofd_demo_store::auth::Auth;
use pofd_demo_store::client::{self, Client};
use pofd_demo_store::server::Guard;
use pofd_demo_store::service::UploadBudget;
use pofd_demo_store::storage::Retention;
use pofd_proto::convert::encode_demo;
use pofd_proto::remote::Remote;
use pofd_proto::v1 as pb;
use tonic::Code;

struct Server {
    url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    _dir: TempDir,
}

struct TempDir(std::path::PathBuf);
impl Drop for TempDir {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn temp_dir(name: &str) -> TempDir {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let p = std::env::temp_dir().join(format!(
        "pofd-store-{name}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ));
    std::fs::create_dir_all(&p).unwrap();
    TempDir(p)
}

async fn start(token: Option<&str>) -> Server {
    start_in(temp_dir("srv"), token).await
}

/// A server over the data directory `dir`.
async fn start_in(dir: TempDir, token: Option<&str>) -> Server {
    start_guarded(dir, Auth::new(token.map(String::from)).into()).await
}

/// A server guarded by `guard` (its token check, and TLS when it has any).
async fn start_guarded(dir: TempDir, guard: Guard) -> Server {
    start_with(dir, guard, Retention::default(), UploadBudget::default()).await
}

/// A server with its retention and upload budget.
async fn start_with(
    dir: TempDir,
    guard: Guard,
    retention: Retention,
    uploads: UploadBudget,
) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let scheme = if guard.tls.is_some() { "https" } else { "http" };
    let url = format!("{scheme}://{}", listener.local_addr().unwrap());
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let data = dir.0.clone();
    let task = tokio::spawn(async move {
        let storage = pofd_demo_store::server::open(&data)
            .await
            .unwrap()
            .with_retention(retention);
        pofd_demo_store::server::serve_storage(listener, storage, guard, uploads, async {
            rx.await.ok();
        })
        .await
        .unwrap();
    });
    Server {
        url,
        stop: Some(tx),
        task,
        _dir: dir,
    }
}

impl Server {
    async fn client(&self) -> Client {
        self.client_with(None).await
    }
    /// A client whose every request carries `token`.
    async fn client_with(&self, token: Option<&str>) -> Client {
        let remote = Remote::new(self.url.clone()).with_token(token.map(String::from));
        client::connect(&remote).await.unwrap()
    }
    async fn stop(mut self) {
        self.stop.take().unwrap().send(()).ok();
        (&mut self.task).await.unwrap();
    }
}

fn hopper_demo(steps: usize, seed: u32, ret: f64) -> Demonstration {
    let value = |i: usize| {
        ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 1000) as f32 / 500.0 - 1.0
    };
    Demonstration {
        env_id: "Hopper-v4".into(),
        source: format!("test seed {seed}"),
        obs_dim: 11,
        action_dim: 3,
        discrete: false,
        obs: (0..steps * 11).map(value).collect(),
        actions: (0..steps * 3).map(|i| value(i + 7)).collect(),
        rewards: Some(vec![ret as f32 / steps as f32; steps]),
        episode_lengths: vec![steps],
        episode_returns: Some(vec![ret]),
        sparse_returns: Some(vec![2.0]),
    }
}

/// A change that makes a demonstration invalid.
type Mutation = Box<dyn Fn(&mut Demonstration)>;

fn code<T: std::fmt::Debug>(r: Result<T, pofd_demo_store::Error>) -> (Code, String) {
    match r {
        Err(pofd_demo_store::Error::Status(s)) => (s.code(), s.message().to_string()),
        other => panic!("expected a gRPC error, got {other:?}"),
    }
}

fn ckpt_info(run: &str, version: u64) -> pb::CheckpointInfo {
    pb::CheckpointInfo {
        run_id: run.into(),
        version,
        env_id: "Hopper-v4".into(),
        iteration: version * 10,
        env_steps: version * 20480,
        recent_returns: vec![100.0, 200.0],
        ..Default::default()
    }
}

#[tokio::test]
async fn demonstrations_and_checkpoints_round_trip_bit_exact() {
    let server = start(None).await;
    let mut c = server.client().await;
    let demo = hopper_demo(1000, 1, 850.0);
    let put = client::put_demo(&mut c, &demo).await.unwrap();
    let info = put.info.unwrap();
    assert!(!put.existed);
    assert_eq!(
        (info.length, info.episodes, info.dense_return),
        (1000, 1, Some(850.0))
    );
    assert_eq!(info.spec.unwrap().id, "Hopper-v4");
    let (got_info, got) = client::get_demo(&mut c, &info.id).await.unwrap();
    assert_eq!(got, demo, "bit-exact");
    assert_eq!(got_info.content_hash, info.content_hash);

    let payload: Vec<u8> = (0..1_000_000u32).map(|i| (i * 7 % 251) as u8).collect();
    let put = client::put_checkpoint(&mut c, ckpt_info("run-a", 3), payload.clone())
        .await
        .unwrap();
    assert_eq!(put.info.unwrap().size_bytes, 1_000_000);
    let (info, data) = client::get_checkpoint(&mut c, "run-a", Some(3))
        .await
        .unwrap();
    assert_eq!(data, payload);
    assert_eq!(
        (info.iteration, info.env_steps, info.recent_returns),
        (30, 61440, vec![100.0, 200.0])
    );
    server.stop().await;
}

#[tokio::test]
async fn payloads_over_4_mib_stream_in_pieces() {
    let server = start(None).await;
    let mut c = server.client().await;
    // 376 x 4000 floats: 6 MB of Humanoid observations, over gRPC's 4 MiB message limit.
    let steps = 4000;
    let demo = Demonstration {
        env_id: "Humanoid-v4".into(),
        source: "big".into(),
        obs_dim: 376,
        action_dim: 17,
        discrete: false,
        obs: (0..steps * 376).map(|i| (i % 977) as f32 * 1e-3).collect(),
        actions: (0..steps * 17).map(|i| (i % 13) as f32 * 0.01).collect(),
        rewards: None,
        episode_lengths: vec![1000; 4],
        episode_returns: None,
        sparse_returns: None,
    };
    assert!(encode_demo(&demo).len() > 5 << 20);
    let id = client::put_demo(&mut c, &demo)
        .await
        .unwrap()
        .info
        .unwrap()
        .id;
    assert_eq!(client::get_demo(&mut c, &id).await.unwrap().1, demo);
    let big: Vec<u8> = (0..(9u32 << 20)).map(|i| (i % 253) as u8).collect();
    client::put_checkpoint(&mut c, ckpt_info("big", 1), big.clone())
        .await
        .unwrap();
    assert_eq!(
        client::get_checkpoint(&mut c, "big", None).await.unwrap().1,
        big
    );
    server.stop().await;
}

#[tokio::test]
async fn lists_filter_by_env_and_return_and_checkpoints_by_run() {
    let server = start(None).await;
    let mut c = server.client().await;
    for (seed, ret) in [(1, 100.0), (2, 500.0), (3, 900.0)] {
        client::put_demo(&mut c, &hopper_demo(20, seed, ret))
            .await
            .unwrap();
    }
    let mut cartpole = hopper_demo(5, 9, 5.0);
    cartpole.env_id = "CartPole-v1".into();
    cartpole.obs_dim = 4;
    cartpole.action_dim = 1;
    cartpole.discrete = true;
    cartpole.obs.truncate(20);
    cartpole.actions = vec![0.0, 1.0, 0.0, 1.0, 1.0];
    client::put_demo(&mut c, &cartpole).await.unwrap();
    let list = |env: &str, lo: Option<f64>, hi: Option<f64>| pb::ListDemosRequest {
        env_id: env.into(),
        min_return: lo,
        max_return: hi,
    };
    let returns = |r: pb::ListDemosResponse| {
        let mut v: Vec<f64> = r.demos.iter().map(|d| d.dense_return.unwrap()).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    assert_eq!(
        c.list_demos(list("", None, None))
            .await
            .unwrap()
            .into_inner()
            .demos
            .len(),
        4
    );
    assert_eq!(
        returns(
            c.list_demos(list("Hopper-v4", None, None))
                .await
                .unwrap()
                .into_inner()
        ),
        [100.0, 500.0, 900.0]
    );
    assert_eq!(
        returns(
            c.list_demos(list("Hopper-v4", Some(200.0), Some(900.0)))
                .await
                .unwrap()
                .into_inner()
        ),
        [500.0, 900.0]
    );
    assert_eq!(
        returns(
            c.list_demos(list("CartPole-v1", None, Some(10.0)))
                .await
                .unwrap()
                .into_inner()
        ),
        [5.0]
    );
    let err = c.list_demos(list("Nope-v0", None, None)).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);

    for (run, v) in [("a", 1), ("a", 2), ("a", 10), ("b", 1)] {
        client::put_checkpoint(&mut c, ckpt_info(run, v), vec![v as u8; 10])
            .await
            .unwrap();
    }
    let versions = |r: pb::ListCheckpointsResponse| {
        r.checkpoints
            .iter()
            .map(|k| (k.run_id.clone(), k.version))
            .collect::<Vec<_>>()
    };
    let a = c
        .list_checkpoints(pb::ListCheckpointsRequest { run_id: "a".into() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        versions(a),
        [("a".into(), 1), ("a".into(), 2), ("a".into(), 10)]
    );
    let all = c
        .list_checkpoints(pb::ListCheckpointsRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert_eq!(all.checkpoints.len(), 4);
    let (latest, data) = client::get_checkpoint(&mut c, "a", None).await.unwrap();
    assert_eq!((latest.version, data), (10, vec![10u8; 10]));
    server.stop().await;
}

#[tokio::test]
async fn re_putting_the_same_content_is_idempotent() {
    let server = start(None).await;
    let mut c = server.client().await;
    let demo = hopper_demo(50, 4, 10.0);
    let first = client::put_demo(&mut c, &demo).await.unwrap();
    let again = client::put_demo(&mut c, &demo).await.unwrap();
    assert!(!first.existed && again.existed);
    assert_eq!(first.info.unwrap().id, again.info.unwrap().id);
    let all = c
        .list_demos(pb::ListDemosRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert_eq!(all.demos.len(), 1);
    let k1 = client::put_checkpoint(&mut c, ckpt_info("r", 1), vec![1, 2, 3])
        .await
        .unwrap();
    let k2 = client::put_checkpoint(&mut c, ckpt_info("r", 1), vec![1, 2, 3])
        .await
        .unwrap();
    assert!(!k1.existed && k2.existed);
    // The same version with other content is refused; the stored one is untouched.
    let (code, msg) = code(client::put_checkpoint(&mut c, ckpt_info("r", 1), vec![9]).await);
    assert_eq!(code, Code::AlreadyExists, "{msg}");
    assert_eq!(
        client::get_checkpoint(&mut c, "r", Some(1))
            .await
            .unwrap()
            .1,
        vec![1, 2, 3]
    );
    server.stop().await;
}

#[tokio::test]
async fn every_validation_error_is_invalid_argument_naming_the_field() {
    let server = start(None).await;
    let mut c = server.client().await;
    let good = hopper_demo(10, 5, 1.0);
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|d| d.env_id = "Hopper-v9".into()), "env_id"),
        (Box::new(|d| d.obs_dim = 12), "obs_dim"),
        (Box::new(|d| d.action_dim = 2), "action_dim"),
        (
            Box::new(|d| {
                d.obs.pop();
            }),
            "obs",
        ),
        (Box::new(|d| d.actions[4] = f32::INFINITY), "actions"),
        (Box::new(|d| d.obs[0] = f32::NAN), "obs"),
        (Box::new(|d| d.rewards = Some(vec![0.0; 3])), "rewards"),
        (Box::new(|d| d.episode_lengths = vec![4, 5]), "obs"),
        (
            Box::new(|d| d.episode_returns = Some(vec![f64::NAN])),
            "episode_returns",
        ),
        (
            Box::new(|d| {
                d.obs.clear();
                d.actions.clear();
                d.rewards = None;
                d.episode_lengths.clear();
                d.episode_returns = None;
                d.sparse_returns = None;
            }),
            "episode_lengths",
        ),
    ];
    for (mutate, field) in cases {
        let mut d = good.clone();
        mutate(&mut d);
        let (code, msg) = code(client::put_demo(&mut c, &d).await);
        assert_eq!(code, Code::InvalidArgument, "{field}: {msg}");
        assert!(msg.contains(field), "{field}: {msg}");
    }
    let (code_empty, msg) = code(client::put_demo_bytes(&mut c, vec![]).await);
    assert_eq!(code_empty, Code::InvalidArgument);
    assert!(msg.contains("empty"), "{msg}");
    let (code_garbage, msg) = code(client::put_demo_bytes(&mut c, vec![0xff; 100]).await);
    assert_eq!(code_garbage, Code::InvalidArgument);
    assert!(msg.contains("Demonstration"), "{msg}");
    // Checkpoints.
    let bad_ckpts: Vec<(pb::CheckpointInfo, Vec<u8>, &str)> = vec![
        (ckpt_info("", 1), vec![1], "run_id"),
        (ckpt_info("a/b", 1), vec![1], "run_id"),
        (
            pb::CheckpointInfo {
                env_id: "Nope".into(),
                ..ckpt_info("a", 1)
            },
            vec![1],
            "env_id",
        ),
        (
            pb::CheckpointInfo {
                recent_returns: vec![f64::INFINITY],
                ..ckpt_info("a", 1)
            },
            vec![1],
            "recent_returns",
        ),
        (ckpt_info("a", 1), vec![], "data"),
    ];
    for (info, data, field) in bad_ckpts {
        let (code, msg) = code(client::put_checkpoint(&mut c, info, data).await);
        assert_eq!(code, Code::InvalidArgument, "{field}: {msg}");
        assert!(msg.contains(field), "{field}: {msg}");
    }
    // A stream that does not start with the info.
    let data_first = vec![pb::PutCheckpointChunk {
        part: Some(pb::put_checkpoint_chunk::Part::Data(vec![1u8].into())),
    }];
    let err = c
        .put_checkpoint(tokio_stream::iter(data_first))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(err.message().contains("info"));
    // Nothing was stored, and missing things are NOT_FOUND.
    assert!(
        c.list_demos(pb::ListDemosRequest::default())
            .await
            .unwrap()
            .into_inner()
            .demos
            .is_empty()
    );
    assert!(
        c.list_checkpoints(pb::ListCheckpointsRequest::default())
            .await
            .unwrap()
            .into_inner()
            .checkpoints
            .is_empty()
    );
    assert_eq!(
        code(client::get_demo(&mut c, "nope").await).0,
        Code::NotFound
    );
    assert_eq!(
        code(client::get_checkpoint(&mut c, "nope", None).await).0,
        Code::NotFound
    );
    server.stop().await;
}

#[tokio::test]
async fn writes_need_the_token_and_reads_do_not() {
    let server = start(Some("s3cret")).await;
    let mut anonymous = server.client().await;
    let mut wrong = server.client_with(Some("wrong")).await;
    let mut c = server.client_with(Some("s3cret")).await;
    let demo = hopper_demo(10, 6, 1.0);
    let (missing, msg) = code(client::put_demo(&mut anonymous, &demo).await);
    assert_eq!(missing, Code::Unauthenticated, "{msg}");
    assert_eq!(
        code(client::put_demo(&mut wrong, &demo).await).0,
        Code::Unauthenticated
    );
    assert_eq!(
        code(client::put_checkpoint(&mut anonymous, ckpt_info("a", 1), vec![1]).await).0,
        Code::Unauthenticated
    );
    let id = client::put_demo(&mut c, &demo)
        .await
        .unwrap()
        .info
        .unwrap()
        .id;
    // Reads are open.
    assert_eq!(client::get_demo(&mut anonymous, &id).await.unwrap().1, demo);
    assert_eq!(
        anonymous
            .list_demos(pb::ListDemosRequest::default())
            .await
            .unwrap()
            .into_inner()
            .demos
            .len(),
        1
    );
    assert_eq!(
        code(client::delete_demo(&mut anonymous, &id).await).0,
        Code::Unauthenticated
    );
    assert!(client::delete_demo(&mut c, &id).await.unwrap());
    assert_eq!(code(client::get_demo(&mut c, &id).await).0, Code::NotFound);
    server.stop().await;
}

#[tokio::test]
async fn a_store_guarding_reads_needs_the_token_for_them() {
    let auth = Auth::new(Some("s3cret".into())).guarding_reads(true);
    let server = start_guarded(temp_dir("reads"), auth.into()).await;
    let mut c = server.client_with(Some("s3cret")).await;
    let mut anonymous = server.client().await;
    let demo = hopper_demo(10, 8, 1.0);
    let id = client::put_demo(&mut c, &demo)
        .await
        .unwrap()
        .info
        .unwrap()
        .id;
    assert_eq!(client::get_demo(&mut c, &id).await.unwrap().1, demo);
    let (refused, msg) = code(client::get_demo(&mut anonymous, &id).await);
    assert_eq!(refused, Code::Unauthenticated, "{msg}");
    assert!(msg.contains("read"), "{msg}");
    let listing = anonymous
        .list_checkpoints(pb::ListCheckpointsRequest::default())
        .await;
    assert_eq!(listing.unwrap_err().code(), Code::Unauthenticated);
    assert_eq!(
        code(client::get_checkpoint(&mut anonymous, "r", None).await).0,
        Code::Unauthenticated
    );
    server.stop().await;
}

#[tokio::test]
async fn health_and_reflection_answer() {
    let server = start(None).await;
    let channel = tonic::transport::Channel::from_shared(server.url.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    let status = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "pofd.v1.DemoStore".into(),
        })
        .await
        .unwrap()
        .into_inner()
        .status;
    assert_eq!(
        status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_request::MessageRequest,
        server_reflection_response::MessageResponse,
    };
    let mut refl = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = refl
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .unwrap()
        .into_inner();
    let resp = stream.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = resp.message_response else {
        panic!("{resp:?}")
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&"pofd.v1.DemoStore".to_string()),
        "{names:?}"
    );
    server.stop().await;
}

/// A byte flipped in a stored demonstration and in a stored checkpoint (the store stopped,
/// its file edited, the store started again): each is refused on read with DATA_LOSS naming
/// it, never served; the listing and the other items still answer.
#[tokio::test]
async fn a_flipped_byte_in_a_stored_item_is_reported_on_read_never_served() {
    let server = start(None).await;
    let mut c = server.client().await;
    let demo = hopper_demo(1000, 9, 700.0);
    let damaged = client::put_demo(&mut c, &demo).await.unwrap().info.unwrap();
    let intact = client::put_demo(&mut c, &hopper_demo(500, 10, 600.0))
        .await
        .unwrap()
        .info
        .unwrap();
    let payload: Vec<u8> = (0..200_000u32).map(|i| (i * 13 % 241) as u8).collect();
    client::put_checkpoint(&mut c, ckpt_info("run-x", 1), payload.clone())
        .await
        .unwrap();
    let Server {
        url: _,
        stop,
        task,
        _dir: dir,
    } = server;
    stop.unwrap().send(()).ok();
    task.await.unwrap();

    // Flip one byte inside each payload where the database file holds it.
    let file = dir.0.join("store.redb");
    let mut bytes = std::fs::read(&file).unwrap();
    let obs: Vec<u8> = demo.obs[200..208]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let mut flipped = 0;
    for pattern in [&obs[..], &payload[5000..5032]] {
        let at: Vec<usize> = bytes
            .windows(pattern.len())
            .enumerate()
            .filter(|(_, w)| *w == pattern)
            .map(|(i, _)| i)
            .collect();
        assert!(!at.is_empty(), "the payload is in the file");
        for i in at {
            bytes[i + 3] ^= 0x10;
            flipped += 1;
        }
    }
    assert!(flipped >= 2);
    std::fs::write(&file, &bytes).unwrap();

    let server = start_in(dir, None).await;
    let mut c = server.client().await;
    let (status, message) = code(client::get_demo(&mut c, &damaged.id).await);
    assert_eq!(status, Code::DataLoss, "{message}");
    assert!(
        message.contains(&damaged.id) && message.contains("content hash"),
        "{message}"
    );
    let (status, message) = code(client::get_checkpoint(&mut c, "run-x", Some(1)).await);
    assert_eq!(status, Code::DataLoss, "{message}");
    assert!(message.contains("run-x version 1"), "{message}");
    let (_, got) = client::get_demo(&mut c, &intact.id).await.unwrap();
    assert_eq!(got, hopper_demo(500, 10, 600.0), "the intact one is served");
    let listed = c.list_demos(pb::ListDemosRequest::default()).await.unwrap();
    assert_eq!(listed.into_inner().demos.len(), 2);
    let Server {
        stop,
        task,
        _dir: dir,
        ..
    } = server;
    stop.unwrap().send(()).ok();
    task.await.unwrap();
    // The offline check (`pofd demo-store --check`) names both damaged items.
    let checked = pofd_demo_store::storage::Storage::open(&dir.0)
        .unwrap()
        .check()
        .unwrap();
    assert_eq!((checked.demos, checked.checkpoints), (2, 1));
    assert_eq!(checked.damaged.len(), 2, "{:?}", checked.damaged);
    assert!(checked.damaged.iter().any(|d| d.contains(&damaged.id)));
    assert!(
        checked
            .damaged
            .iter()
            .any(|d| d.contains("run-x version 1"))
    );
}

/// A 0-byte database file is an error naming it, not a new, empty store.
#[tokio::test]
async fn an_empty_database_file_is_refused_at_open() {
    let dir = temp_dir("empty");
    std::fs::write(dir.0.join("store.redb"), b"").unwrap();
    let Err(e) = pofd_demo_store::server::open(&dir.0).await else {
        panic!("an empty file opened as a store");
    };
    assert!(e.to_string().contains("is empty (0 bytes)"), "{e}");
    assert_eq!(
        std::fs::metadata(dir.0.join("store.redb")).unwrap().len(),
        0
    );
}

fn versions(list: &[pb::CheckpointInfo]) -> Vec<u64> {
    list.iter().map(|c| c.version).collect()
}

async fn listed(c: &mut Client, run: &str) -> Vec<u64> {
    let req = pb::ListCheckpointsRequest { run_id: run.into() };
    versions(
        &c.list_checkpoints(req)
            .await
            .unwrap()
            .into_inner()
            .checkpoints,
    )
}

#[tokio::test]
async fn retention_keeps_the_newest_and_the_best_and_rm_deletes_with_the_token() {
    let retention = Retention { keep_newest: 3 };
    let auth = Auth::new(Some("s3cret".into()));
    let server = start_with(
        temp_dir("keep"),
        auth.into(),
        retention,
        UploadBudget::default(),
    )
    .await;
    let mut c = server.client_with(Some("s3cret")).await;
    for v in 1..=8u64 {
        let mut info = ckpt_info("kept", v);
        // Version 2 is the best; the others climb slowly below it.
        info.recent_returns = vec![if v == 2 { 500.0 } else { 100.0 + v as f64 }];
        client::put_checkpoint(&mut c, info, vec![v as u8; 64])
            .await
            .unwrap();
    }
    client::put_checkpoint(&mut c, ckpt_info("other", 1), vec![1])
        .await
        .unwrap();
    assert_eq!(listed(&mut c, "kept").await, vec![2, 6, 7, 8]);
    assert_eq!(
        listed(&mut c, "other").await,
        vec![1],
        "another run is untouched"
    );
    // The newest is still served whole.
    let (info, data) = client::get_checkpoint(&mut c, "kept", None).await.unwrap();
    assert_eq!((info.version, data), (8, vec![8u8; 64]));

    let mut anonymous = server.client().await;
    let (refused, _) = code(client::delete_checkpoints(&mut anonymous, "kept", Some(7)).await);
    assert_eq!(refused, Code::Unauthenticated);
    assert_eq!(
        client::delete_checkpoints(&mut c, "kept", Some(7))
            .await
            .unwrap(),
        1
    );
    assert_eq!(
        client::delete_checkpoints(&mut c, "kept", Some(7))
            .await
            .unwrap(),
        0
    );
    assert_eq!(listed(&mut c, "kept").await, vec![2, 6, 8]);
    assert_eq!(
        client::delete_checkpoints(&mut c, "kept", None)
            .await
            .unwrap(),
        3
    );
    assert!(listed(&mut c, "kept").await.is_empty());
    assert_eq!(
        code(client::get_checkpoint(&mut c, "kept", None).await).0,
        Code::NotFound
    );
    assert_eq!(
        code(client::delete_checkpoints(&mut c, "bad run/id", None).await).0,
        Code::InvalidArgument
    );
    server.stop().await;
}

#[tokio::test]
async fn a_put_beyond_the_upload_budget_is_refused_and_frees_what_it_held() {
    let budget = UploadBudget::new(4 << 20, std::time::Duration::from_millis(200));
    let server = start_with(
        temp_dir("budget"),
        Guard::default(),
        Retention::default(),
        budget,
    )
    .await;
    let mut c = server.client().await;
    let (exhausted, msg) =
        code(client::put_checkpoint(&mut c, ckpt_info("big", 1), vec![7u8; 6 << 20]).await);
    assert_eq!(exhausted, Code::ResourceExhausted, "{msg}");
    assert!(msg.contains("upload budget of 4 MiB"), "{msg}");
    // What the refused put held is free again: a put within the budget goes through.
    client::put_checkpoint(&mut c, ckpt_info("big", 2), vec![7u8; 3 << 20])
        .await
        .unwrap();
    assert_eq!(listed(&mut c, "big").await, vec![2]);
    server.stop().await;
}
