//! The decoders and validators on arbitrary input: no panic, only errors. Each property runs
//! its case count (printed) of generated inputs.

use pofd_demo_store::convert::decode_demo;
use pofd_demo_store::npz;
use pofd_proto::v1 as pb;
use proptest::prelude::*;
use prost::Message;

const CASES: u32 = 3000;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn arbitrary_bytes_never_panic_the_demo_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let _ = decode_demo(&bytes);
    }

    #[test]
    fn arbitrary_messages_never_panic_the_validator(
        env in prop::sample::select(vec!["Hopper-v4", "CartPole-v1", "Humanoid-v4", "Nope", ""]),
        obs_dim in 0u32..400,
        action_dim in 0u32..20,
        discrete in any::<bool>(),
        obs in proptest::collection::vec(any::<f32>(), 0..200),
        actions in proptest::collection::vec(any::<f32>(), 0..60),
        rewards in proptest::collection::vec(any::<f32>(), 0..20),
        lengths in proptest::collection::vec(0u32..50, 0..5),
        returns in proptest::collection::vec(any::<f64>(), 0..5),
    ) {
        let msg = pb::Demonstration {
            env_id: env.into(), source: String::new(), obs_dim, action_dim, discrete, obs, actions,
            rewards, episode_lengths: lengths, episode_returns: returns.clone(), sparse_returns: returns,
        };
        let _ = decode_demo(&msg.encode_to_vec());
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_npz_reader(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let spec = pofd_core::env::spec("Hopper-v4").unwrap();
        let _ = npz::import(&bytes, spec, "fuzz");
    }

    #[test]
    fn corrupted_valid_npz_files_never_panic_the_reader(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut file = valid_npz();
        for (at, byte) in flips {
            let i = at.index(file.len());
            file[i] = byte;
        }
        let keep = cut.index(file.len() + 1).max(file.len() / 2);
        file.truncate(keep);
        let spec = pofd_core::env::spec("Hopper-v4").unwrap();
        let _ = npz::import(&file, spec, "fuzz");
    }

    #[test]
    fn arbitrary_npy_bytes_never_panic_the_array_parser(
        header in "[ -~]{0,120}",
        body in proptest::collection::vec(any::<u8>(), 0..256),
        version in 0u8..4,
    ) {
        let mut bytes = b"\x93NUMPY".to_vec();
        bytes.extend_from_slice(&[version, 0]);
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&body);
        let _ = npz::parse_npy("x", &bytes);
    }
}

fn valid_npz() -> Vec<u8> {
    let demo = pofd_core::demo::Demonstration {
        env_id: "Hopper-v4".into(),
        source: "fuzz".into(),
        obs_dim: 11,
        action_dim: 3,
        discrete: false,
        obs: vec![0.25; 5 * 11],
        actions: vec![0.5; 5 * 3],
        rewards: Some(vec![1.0; 5]),
        episode_lengths: vec![5],
        episode_returns: Some(vec![5.0]),
        sparse_returns: None,
    };
    npz::export(&demo).unwrap()
}

#[test]
fn report_case_counts() {
    println!(
        "fuzz: {CASES} generated inputs for each of 5 properties ({} in all)",
        5 * CASES
    );
}
