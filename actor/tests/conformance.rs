//! Replays gymnasium 0.29.1 + MuJoCo 2.2.2 reference trajectories and demands that every
//! value agree bit for bit: the files write each float64 so that it round-trips exactly
//! (Python's repr, read back with serde_json's `float_roundtrip`), and our envs make the same
//! MuJoCo calls and the same floating-point operations in the same order as gymnasium's, so
//! no field needs an ulp of slack. The printed table shows the largest difference per env.
//!
//! Reads every `*.json.gz` (or `*.json`) in `$POFD_CONFORMANCE_DIR` (default
//! `actor/tests/conformance`, recorded by `tools/record_conformance.py`; a relative path is
//! taken from the repository root). For each case:
//! reset to the recorded state (`qpos_set`/`qvel_set`, or the classic state), apply the
//! recorded actions, and compare obs, reward, terminated, truncated, info terms, qpos, qvel,
//! qacc_warmstart and time after every step; the reset's obs, state and info too. Every env
//! the registry knows must have a reference file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use pofd_actor::envs;
use pofd_actor::mujoco::ObjKind;
use pofd_core::{Env, SimState};
use serde_json::Value;

fn conformance_dir() -> PathBuf {
    // The runner's CARGO_MANIFEST_DIR, not the compile-time one: CI reuses one target
    // directory across clones at different paths, and an unchanged test binary keeps the
    // path of the clone that built it.
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    let root = manifest.join("..");
    match std::env::var_os("POFD_CONFORMANCE_DIR") {
        Some(dir) => root.join(dir),
        None => root.join("actor/tests/conformance"),
    }
}

fn reference_files() -> Vec<PathBuf> {
    let dir = conformance_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read conformance dir {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.to_string_lossy();
            name.ends_with(".json") || name.ends_with(".json.gz")
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no *.json(.gz) in {}", dir.display());
    files
}

fn load(path: &Path) -> Value {
    let file = std::fs::File::open(path).unwrap();
    let parsed = if path.extension().is_some_and(|x| x == "gz") {
        serde_json::from_reader(std::io::BufReader::new(flate2::read::GzDecoder::new(file)))
    } else {
        serde_json::from_reader(std::io::BufReader::new(file))
    };
    parsed.unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A float as the files write it: a number, or "inf"/"-inf"/"nan".
fn num(v: &Value) -> f64 {
    match v {
        Value::Number(n) => n.as_f64().unwrap(),
        Value::String(s) => match s.as_str() {
            "inf" => f64::INFINITY,
            "-inf" => f64::NEG_INFINITY,
            "nan" => f64::NAN,
            other => panic!("not a float: {other}"),
        },
        Value::Bool(b) => f64::from(u8::from(*b)),
        other => panic!("not a float: {other}"),
    }
}

fn nums(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().map(num).collect(),
        scalar => vec![num(scalar)],
    }
}

/// Largest difference seen per quantity, with where it was.
#[derive(Default)]
struct Diffs {
    max: BTreeMap<String, (f64, String)>,
    compared: usize,
    failures: Vec<String>,
}

impl Diffs {
    fn compare(&mut self, what: &str, at: &str, ours: &[f64], theirs: &[f64]) {
        if ours.len() != theirs.len() {
            self.failures.push(format!(
                "{at}: {what} has {} entries, reference {}",
                ours.len(),
                theirs.len()
            ));
            return;
        }
        self.compared += ours.len();
        for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
            // Bit for bit: -0.0 is not 0.0, and any NaN matches only a NaN.
            let same = a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
            let d = if same {
                0.0
            } else if a == b {
                // 0.0 against -0.0: report the smallest positive difference.
                f64::from_bits(1)
            } else {
                (a - b).abs()
            };
            let entry = self
                .max
                .entry(what.to_string())
                .or_insert((0.0, String::new()));
            if d > entry.0 || d.is_nan() {
                *entry = (d, format!("{at}[{i}]"));
            }
            if !same {
                self.failures.push(format!(
                    "{at}: {what}[{i}] = {a:e}, reference {b:e} (diff {d:e})"
                ));
            }
        }
    }

    fn flag(&mut self, what: &str, at: &str, ours: bool, theirs: bool) {
        self.compare(
            what,
            at,
            &[f64::from(u8::from(ours))],
            &[f64::from(u8::from(theirs))],
        );
    }

    fn largest(&self) -> f64 {
        self.max.values().map(|(d, _)| *d).fold(0.0, f64::max)
    }
}

fn compare_state(diffs: &mut Diffs, at: &str, env: &dyn Env, record: &Value) {
    match env.state() {
        SimState::Classic { state } => diffs.compare("state", at, &state, &nums(&record["state"])),
        SimState::Mujoco {
            qpos,
            qvel,
            qacc_warmstart,
            time,
        } => {
            diffs.compare("qpos", at, &qpos, &nums(&record["qpos"]));
            diffs.compare("qvel", at, &qvel, &nums(&record["qvel"]));
            if let Some(w) = record.get("qacc_warmstart") {
                diffs.compare("qacc_warmstart", at, &qacc_warmstart.unwrap(), &nums(w));
            }
            if let Some(t) = record.get("time") {
                diffs.compare("time", at, &[time], &[num(t)]);
            }
        }
    }
}

fn replay_file(path: &Path) -> (String, usize, Diffs) {
    let reference = load(path);
    let id = reference["env_id"].as_str().unwrap().to_string();
    let mut env = envs::make(&id).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut diffs = Diffs::default();
    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut steps = 0;
    for case in reference["cases"].as_array().unwrap() {
        let seed = &case["seed"];
        let reset = &case["reset"];
        let state = match reset.get("state") {
            Some(s) => SimState::Classic { state: nums(s) },
            None => SimState::Mujoco {
                qpos: nums(&reset["qpos_set"]),
                qvel: nums(&reset["qvel_set"]),
                qacc_warmstart: None,
                time: reset.get("time").map_or(0.0, num),
            },
        };
        env.reset_to(&state, &mut obs).unwrap();
        let at = format!("{id} seed {seed} reset");
        diffs.compare("obs", &at, &obs, &nums(&reset["obs"]));
        // Our reset returns no info terms (the trait has none to return), which is right only
        // while gymnasium's reset info is empty too.
        let reset_info = reset["info"].as_object().expect("reset info is an object");
        if !reset_info.is_empty() {
            let keys: Vec<&String> = reset_info.keys().collect();
            diffs.failures.push(format!(
                "{at}: reference reset info {keys:?}, ours has none"
            ));
        }
        compare_state(&mut diffs, &at, env.as_ref(), reset);
        for record in case["steps"].as_array().unwrap() {
            let at = format!("{id} seed {seed} step {}", record["t"]);
            let step = env.step(&nums(&record["action"]), &mut obs).unwrap();
            steps += 1;
            diffs.compare("obs", &at, &obs, &nums(&record["obs"]));
            diffs.compare("reward", &at, &[step.reward], &[num(&record["reward"])]);
            diffs.flag(
                "terminated",
                &at,
                step.terminated,
                record["terminated"].as_bool().unwrap(),
            );
            diffs.flag(
                "truncated",
                &at,
                step.truncated,
                record["truncated"].as_bool().unwrap(),
            );
            if let Some(w) = &step.warning {
                diffs
                    .failures
                    .push(format!("{at}: unexpected simulator warning {w:?}"));
            }
            let info = record["info"].as_object().unwrap();
            let ours: Vec<&str> = step.info.iter().map(|(k, _)| k).collect();
            let theirs: Vec<&str> = info.keys().map(String::as_str).collect();
            let (mut a, mut b) = (ours.clone(), theirs.clone());
            a.sort();
            b.sort();
            if a != b {
                diffs
                    .failures
                    .push(format!("{at}: info keys {ours:?}, reference {theirs:?}"));
            }
            for (key, value) in info {
                if let Some(v) = step.info.get(key) {
                    diffs.compare(&format!("info.{key}"), &at, &[v], &[num(value)]);
                }
            }
            compare_state(&mut diffs, &at, env.as_ref(), record);
        }
    }
    (id, steps, diffs)
}

#[test]
fn replays_every_reference_trajectory_bit_for_bit() {
    let mut failures = Vec::new();
    println!("on {}", pofd_actor::mujoco::library());
    println!(
        "{:<28} {:>6} {:>8}  largest |diff| (quantity at place)",
        "env", "steps", "values"
    );
    for path in reference_files() {
        let (id, steps, diffs) = replay_file(&path);
        let largest = diffs.largest();
        let place = match diffs.max.iter().max_by(|a, b| a.1.0.total_cmp(&b.1.0)) {
            Some((what, (_, at))) if largest > 0.0 => format!("{what} at {at}"),
            _ => "bit-identical".to_string(),
        };
        println!(
            "{id:<28} {steps:>6} {:>8}  {largest:e}  ({place})",
            diffs.compared
        );
        failures.extend(diffs.failures.into_iter().take(10));
    }
    assert!(
        failures.is_empty(),
        "values that differ from the reference:\n{}",
        failures.join("\n")
    );
}

#[test]
fn every_registered_env_has_a_reference_file() {
    let recorded: Vec<String> = reference_files()
        .iter()
        .map(|p| load(p)["env_id"].as_str().unwrap().to_string())
        .collect();
    let missing: Vec<&str> = pofd_core::env::ENV_SPECS
        .iter()
        .map(|s| s.id)
        .filter(|id| !recorded.iter().any(|r| r == id))
        .collect();
    assert!(
        missing.is_empty(),
        "registered envs without a reference trajectory in {}: {missing:?} \
         (record them with tools/record_conformance.py)",
        conformance_dir().display()
    );
}

#[test]
fn models_carry_the_reference_physical_parameters() {
    for path in reference_files() {
        let reference = load(&path);
        let Some(mj) = reference.get("mujoco") else {
            continue;
        };
        let id = reference["env_id"].as_str().unwrap();
        let model = envs::model(id).unwrap().expect("MuJoCo env has a model");
        let spec = pofd_core::env::spec(id).unwrap();
        let count = |k: &str| mj[k].as_u64().unwrap() as usize;
        assert_eq!(
            (model.nq(), model.nv(), model.nu(), model.nbody()),
            (count("nq"), count("nv"), count("nu"), count("nbody")),
            "{id}: sizes"
        );
        assert_eq!(model.timestep(), num(&mj["timestep"]), "{id}: timestep");
        assert_eq!(
            model.integrator() as u64,
            mj["integrator"].as_u64().unwrap(),
            "{id}"
        );
        assert_eq!(spec.dt, Some(num(&mj["dt"])), "{id}: dt");
        assert_eq!(
            spec.dt.unwrap(),
            model.timestep() * count("frame_skip") as f64,
            "{id}: frame_skip"
        );
        assert_eq!(
            model.qpos0(),
            nums(&mj["init_qpos"]).as_slice(),
            "{id}: init_qpos"
        );
        assert_eq!(
            model.body_mass(),
            nums(&mj["body_mass"]).as_slice(),
            "{id}: body_mass"
        );
        assert_eq!(
            model.actuator_ctrlrange(),
            nums(&mj["actuator_ctrlrange"]).as_slice(),
            "{id}: ctrlrange"
        );
        let names = |kind, key: &str| {
            let want: Vec<String> = mj[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|n| n.as_str().unwrap_or("").to_string())
                .collect();
            let have: Vec<String> = (0..want.len()).map(|i| model.name(kind, i)).collect();
            assert_eq!(have, want, "{id}: {key}");
        };
        names(ObjKind::Body, "body_names");
        names(ObjKind::Joint, "joint_names");
        names(ObjKind::Actuator, "actuator_names");
        if mj.get("site_names").is_some() {
            names(ObjKind::Site, "site_names");
        }
        // The action space is the model's ctrlrange.
        let range = model.actuator_ctrlrange();
        let space = spec.action_space();
        let pofd_core::Space::Box { low, high } = space else {
            panic!("{id}: MuJoCo env with a discrete action space")
        };
        for (i, lh) in range.chunks_exact(2).enumerate() {
            assert_eq!((low[i], high[i]), (lh[0], lh[1]), "{id}: action bound {i}");
        }
        assert_eq!(
            spec.max_episode_steps as u64,
            reference["max_episode_steps"].as_u64().unwrap()
        );
    }
}
