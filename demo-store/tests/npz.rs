//! .npz import and export on files in the layouts of docs/NPZ.md (written here with the same byte
//! layout numpy uses, and read back by export -> import).

use pofd_core::demo::Demonstration;
use pofd_demo_store::npz;

fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}\n");
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// (key, .npy bytes) pairs of an .npz.
type Entries<'a> = Vec<(&'a str, Vec<u8>)>;

fn npz(entries: &[(&str, Vec<u8>)]) -> Vec<u8> {
    use std::io::Write;
    let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, data) in entries {
        z.start_file(
            format!("{name}.npy"),
            zip::write::SimpleFileOptions::default(),
        )
        .unwrap();
        z.write_all(data).unwrap();
    }
    z.finish().unwrap().into_inner()
}

fn f64s(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn baselines_layout_with_float64_and_integer_actions() {
    let spec = pofd_core::env::spec("CartPole-v1").unwrap();
    let obs: Vec<f64> = (0..2 * 3 * 4).map(|i| i as f64 * 0.25).collect();
    let acs: Vec<u8> = [0i64, 1, 1, 0, 0, 1]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let file = npz(&[
        ("obs", npy("<f8", &[2, 3, 4], &f64s(&obs))),
        ("acs", npy("<i8", &[2, 3], &acs)),
        ("rews", npy("<f8", &[2, 3], &f64s(&[1.0; 6]))),
        ("ep_rets", npy("<f8", &[2], &f64s(&[3.0, 3.0]))),
    ]);
    let (d, notes) = npz::import(&file, spec, "t").unwrap();
    assert_eq!(d.episode_lengths, [3, 3]);
    assert_eq!(d.actions, [0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
    assert_eq!(d.obs[5], 1.25);
    assert_eq!(d.episode_returns, Some(vec![3.0, 3.0]));
    assert!(
        notes.iter().any(|n| n.contains("baselines"))
            && notes.iter().any(|n| n.contains("integer"))
    );
}

#[test]
fn flat_layout_with_one_hot_and_whole_float_actions() {
    let spec = pofd_core::env::spec("CartPole-v1").unwrap();
    let obs = f32s(&[0.5; 5 * 4]);
    let one_hot = f32s(&[1., 0., 0., 1., 0., 1., 1., 0., 1., 0.]);
    let lens: Vec<u8> = [2i64, 3].iter().flat_map(|x| x.to_le_bytes()).collect();
    let (d, notes) = npz::import(
        &npz(&[
            ("obs", npy("<f4", &[5, 4], &obs)),
            ("acs", npy("<f4", &[5, 2], &one_hot)),
            ("ep_lens", npy("<i8", &[2], &lens)),
        ]),
        spec,
        "t",
    )
    .unwrap();
    assert_eq!(d.actions, [0.0, 1.0, 1.0, 0.0, 0.0]);
    assert!(notes.iter().any(|n| n.contains("one-hot")));
    let whole = f64s(&[1.0, 0.0, 1.0, 1.0, 0.0]);
    let (d, notes) = npz::import(
        &npz(&[
            ("obs", npy("<f4", &[5, 4], &obs)),
            ("acs", npy("<f8", &[5], &whole)),
            ("ep_lens", npy("<i8", &[2], &lens)),
        ]),
        spec,
        "t",
    )
    .unwrap();
    assert_eq!(d.actions, [1.0, 0.0, 1.0, 1.0, 0.0]);
    assert!(notes.iter().any(|n| n.contains("whole-number float")));
}

#[test]
fn export_then_import_is_exact() {
    let spec = pofd_core::env::spec("Hopper-v4").unwrap();
    let demo = Demonstration {
        env_id: "Hopper-v4".into(),
        source: "t".into(),
        obs_dim: 11,
        action_dim: 3,
        discrete: false,
        obs: (0..7 * 11).map(|i| i as f32 * 0.1).collect(),
        actions: (0..7 * 3).map(|i| i as f32 * -0.01).collect(),
        rewards: Some(vec![0.5; 7]),
        episode_lengths: vec![4, 3],
        episode_returns: Some(vec![2.0, 1.5]),
        sparse_returns: None,
    };
    let (back, _) = npz::import(&npz::export(&demo).unwrap(), spec, "t").unwrap();
    assert_eq!(back, demo);
}

#[test]
fn bad_files_name_the_key_and_the_numbers() {
    let spec = pofd_core::env::spec("Hopper-v4").unwrap();
    let obs = f32s(&[0.0; 4 * 11]);
    let acs = f32s(&[0.0; 4 * 3]);
    let lens = |v: &[i64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let cases: Vec<(Entries, &str)> = vec![
        (vec![("acs", npy("<f4", &[4, 3], &acs))], "obs: missing"),
        (
            vec![
                ("obs", npy("<f4", &[4, 11], &obs)),
                ("acs", npy("<f4", &[4, 3], &acs)),
            ],
            "ep_lens",
        ),
        (
            vec![
                ("obs", npy("<f4", &[4, 11], &obs)),
                ("acs", npy("<f4", &[4, 3], &acs)),
                ("ep_lens", npy("<i8", &[2], &lens(&[2, 3]))),
            ],
            "ep_lens: sums to 5, but obs has 4",
        ),
        (
            vec![
                ("obs", npy("<f4", &[4, 11], &obs)),
                ("acs", npy("<f4", &[4, 2], &f32s(&[0.0; 8]))),
                ("ep_lens", npy("<i8", &[1], &lens(&[4]))),
            ],
            "acs: shape [4, 2]",
        ),
        (
            vec![
                ("obs", npy("<f4", &[4, 10], &f32s(&[0.0; 40]))),
                ("acs", npy("<f4", &[4, 3], &acs)),
                ("ep_lens", npy("<i8", &[1], &lens(&[4]))),
            ],
            "observation size 10",
        ),
        (
            vec![
                (
                    "obs",
                    npy("<f4", &[1, 4, 11], &{
                        let mut o = obs.clone();
                        o[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
                        o
                    }),
                ),
                ("acs", npy("<f4", &[1, 4, 3], &acs)),
            ],
            "obs: entry 0 is not finite",
        ),
        (
            vec![
                ("obs", npy("<f4", &[0, 11], &[])),
                ("acs", npy("<f4", &[0, 3], &[])),
                ("ep_lens", npy("<i8", &[0], &[])),
            ],
            "no step",
        ),
    ];
    for (entries, needle) in cases {
        let err = npz::import(&npz(&entries), spec, "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{needle}: {err}");
    }
    assert!(
        npz::import(b"not a zip", spec, "t")
            .unwrap_err()
            .to_string()
            .contains("zip")
    );
}
