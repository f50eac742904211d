//! The live policy's gRPC surface through the CLI: `pofd serve` over a checkpoint, and
//! `pofd policy info|act|watch` against it, bad requests included.

use std::io::{BufRead, BufReader};
use std::process::Stdio;

use pofd_e2e::*;

#[test]
fn serve_answers_info_act_and_watch_and_refuses_bad_observations() {
    let dir = scratch("policy");
    let out = dir.join("train");
    pofd_ok(&[
        "train",
        "--preset",
        "cartpole",
        "--steps",
        "4096",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let ckpt = out.join("final.ckpt");
    let mut serve = Reaped(
        pofd()
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--run",
                "policy-test",
                "--checkpoint",
            ])
            .arg(&ckpt)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(serve.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.split_whitespace().last().unwrap().to_string();
    let policy = |args: &[&str]| {
        pofd()
            .args(["policy", "--learner", &url, "--json"])
            .args(args)
            .output()
            .unwrap()
    };

    let info = policy(&["info"]);
    assert!(info.status.success());
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["run"], "policy-test");
    assert_eq!(info["env"], "CartPole-v1");
    assert_eq!(info["version"], 16, "4096 steps of 256 per update: {info}");
    assert_eq!(info["env_steps"], 4096);

    let act = policy(&["act", "--obs", "0.01,0,0.02,0", "--obs=-0.01,0,-0.2,-1"]);
    assert!(act.status.success());
    let act: serde_json::Value = serde_json::from_slice(&act.stdout).unwrap();
    let actions = act["actions"].as_array().unwrap();
    assert_eq!(actions.len(), 2, "one action per row: {act}");
    for a in actions {
        let a = a[0].as_f64().unwrap();
        assert!(a == 0.0 || a == 1.0, "{act}");
    }
    // Deterministic answers repeat; seeded samples repeat too.
    let again: serde_json::Value = serde_json::from_slice(
        &policy(&["act", "--obs", "0.01,0,0.02,0", "--obs=-0.01,0,-0.2,-1"]).stdout,
    )
    .unwrap();
    assert_eq!(again, act);
    let sample =
        |seed: &str| policy(&["act", "--obs", "0,0,0,0", "--sample", "--seed", seed]).stdout;
    assert_eq!(sample("5"), sample("5"));

    let watch = policy(&["watch", "--count", "1"]);
    let v: serde_json::Value = serde_json::from_slice(&watch.stdout).unwrap();
    assert_eq!(v["version"], 16);

    for (obs, says) in [
        ("0.1,0,0.05", "not a whole number of rows of 4"),
        ("0.1,0,nan,0", "row 0, column 2) is not finite"),
    ] {
        let bad = policy(&["act", "--obs", obs]);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(
            !bad.status.success() && err.contains("invalid argument"),
            "{err}"
        );
        assert!(err.contains(says), "{err}");
    }
    // Bytes that are no ActRequest at all: the caller's error, not the server's.
    let status = raw_act(&url, vec![0x0a, 0xff, 0xff, 0xff]);
    assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
    assert!(
        status.message().contains("pofd.v1.ActRequest"),
        "{status:?}"
    );
    kill(serve.id(), "TERM");
    assert!(
        serve.wait().unwrap().success(),
        "SIGTERM stops serve cleanly"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Sends `bytes` as the body of a `pofd.v1.PolicyService/Act` call; returns its status.
fn raw_act(url: &str, bytes: Vec<u8>) -> tonic::Status {
    use tonic::codec::{Codec, EncodeBuf, Encoder};
    struct Raw;
    impl Encoder for Raw {
        type Item = Vec<u8>;
        type Error = tonic::Status;
        fn encode(&mut self, item: Vec<u8>, buf: &mut EncodeBuf<'_>) -> Result<(), Self::Error> {
            bytes::BufMut::put_slice(buf, &item);
            Ok(())
        }
    }
    struct RawCodec;
    impl Codec for RawCodec {
        type Encode = Vec<u8>;
        type Decode = pofd_proto::v1::ActResponse;
        type Encoder = Raw;
        type Decoder = tonic_prost::ProstDecoder<pofd_proto::v1::ActResponse>;
        fn encoder(&mut self) -> Raw {
            Raw
        }
        fn decoder(&mut self) -> Self::Decoder {
            tonic_prost::ProstDecoder::default()
        }
    }
    let url = url.to_string();
    tokio::runtime::Runtime::new()
        .unwrap()
        .block_on(async move {
            let channel = tonic::transport::Endpoint::from_shared(url)
                .unwrap()
                .connect()
                .await
                .unwrap();
            let mut grpc = tonic::client::Grpc::new(channel);
            grpc.ready().await.unwrap();
            let path = "/pofd.v1.PolicyService/Act".parse().unwrap();
            grpc.unary(tonic::Request::new(bytes), path, RawCodec)
                .await
                .expect_err("garbage is refused")
        })
}
