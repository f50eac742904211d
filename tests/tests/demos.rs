//! `pofd demos` and `pofd checkpoints` against a real `pofd demo-store` process.

use std::process::Output;

fn pofd(args: &[&str]) -> Output {
    pofd_e2e::pofd().args(args).output().expect("pofd runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Writes a flat-layout CartPole .npz the way numpy lays it out.
fn cartpole_npz(path: &std::path::Path) {
    use std::io::Write;
    let npy = |descr: &str, shape: &str, data: Vec<u8>| {
        let header =
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}\n");
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend(data);
        out
    };
    let obs: Vec<u8> = (0..24)
        .flat_map(|i| (i as f32 * 0.01).to_le_bytes())
        .collect();
    let acs: Vec<u8> = [0i64, 1, 1, 0, 1, 0]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let lens: Vec<u8> = [4i64, 2].iter().flat_map(|x| x.to_le_bytes()).collect();
    let rets: Vec<u8> = [4.0f64, 2.0].iter().flat_map(|x| x.to_le_bytes()).collect();
    let mut z = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    for (name, data) in [
        ("obs", npy("<f4", "(6, 4)", obs)),
        ("acs", npy("<i8", "(6,)", acs)),
        ("ep_lens", npy("<i8", "(2,)", lens)),
        ("ep_rets", npy("<f8", "(2,)", rets)),
    ] {
        z.start_file(
            format!("{name}.npy"),
            zip::write::SimpleFileOptions::default(),
        )
        .unwrap();
        z.write_all(&data).unwrap();
    }
    z.finish().unwrap();
}

#[test]
fn import_list_export_remove_and_checkpoints_through_the_cli() {
    let dir = std::env::temp_dir().join(format!("pofd-cli-demos-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let token = dir.join("token");
    pofd_e2e::write_token(&token, "t0ken");
    let (mut server, store) = pofd_e2e::spawn_store(
        &dir.join("data"),
        &["--token-file", token.to_str().unwrap()],
    );
    let file = dir.join("demo.npz");
    cartpole_npz(&file);
    let (f, t) = (file.to_str().unwrap(), token.to_str().unwrap());

    let no_token = pofd(&[
        "demos",
        "--store",
        &store,
        "import",
        f,
        "--env",
        "CartPole-v1",
    ]);
    assert_eq!(no_token.status.code(), Some(1));
    assert!(
        text(&no_token.stderr).contains("Bearer"),
        "{}",
        text(&no_token.stderr)
    );
    let wrong_env = pofd(&[
        "demos",
        "--store",
        &store,
        "--token-file",
        t,
        "import",
        f,
        "--env",
        "Hopper-v4",
    ]);
    assert!(
        text(&wrong_env.stderr).contains("observation size 4"),
        "{}",
        text(&wrong_env.stderr)
    );

    let put = pofd(&[
        "demos",
        "--store",
        &store,
        "--token-file",
        t,
        "--json",
        "import",
        f,
        "--env",
        "CartPole-v1",
    ]);
    assert!(put.status.success(), "{}", text(&put.stderr));
    let put: serde_json::Value = serde_json::from_slice(&put.stdout).unwrap();
    let id = put["id"].as_str().unwrap().to_string();
    assert_eq!(put["existed"], false);

    let ls = pofd(&[
        "demos",
        "--store",
        &store,
        "--json",
        "ls",
        "--env",
        "CartPole-v1",
        "--min-return",
        "2.5",
    ]);
    let rows: serde_json::Value = serde_json::from_slice(&ls.stdout).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 1);
    assert_eq!(rows[0]["dense_return"], 3.0);
    assert_eq!(rows[0]["length"], 6);
    let table = pofd(&["demos", "--store", &store, "ls"]);
    assert!(text(&table.stdout).contains(&id));

    let out = dir.join("out.npz");
    let export = pofd(&[
        "demos",
        "--store",
        &store,
        "export",
        &id,
        out.to_str().unwrap(),
    ]);
    assert!(export.status.success(), "{}", text(&export.stderr));
    let again = pofd(&[
        "demos",
        "--store",
        &store,
        "--token-file",
        t,
        "--json",
        "import",
        out.to_str().unwrap(),
        "--env",
        "CartPole-v1",
        "--source",
        &format!("import:{f}"),
    ]);
    let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(
        again["id"],
        id.as_str(),
        "export -> import is the same content"
    );
    assert_eq!(again["existed"], true);

    let rm = pofd(&["demos", "--store", &store, "--token-file", t, "rm", &id]);
    assert!(rm.status.success(), "{}", text(&rm.stderr));
    let rm_again = pofd(&["demos", "--store", &store, "--token-file", t, "rm", &id]);
    assert_eq!(rm_again.status.code(), Some(1));

    let ls = pofd(&["checkpoints", "--store", &store, "--json", "ls"]);
    assert_eq!(text(&ls.stdout).trim(), "[]");
    let get = pofd(&[
        "checkpoints",
        "--store",
        &store,
        "get",
        "--run",
        "nope",
        "--out",
        dir.join("c").to_str().unwrap(),
    ]);
    assert_eq!(get.status.code(), Some(1));
    assert!(
        text(&get.stderr).contains("no checkpoint"),
        "{}",
        text(&get.stderr)
    );

    let rm = pofd(&[
        "checkpoints",
        "--store",
        &store,
        "--token-file",
        t,
        "rm",
        "--run",
        "nope",
        "--all",
    ]);
    assert_eq!(rm.status.code(), Some(1));
    assert!(
        text(&rm.stderr).contains("has no checkpoint"),
        "{}",
        text(&rm.stderr)
    );
    let unsaid = pofd(&["checkpoints", "--store", &store, "rm", "--run", "nope"]);
    assert_eq!(unsaid.status.code(), Some(2), "rm needs --version or --all");

    let down = pofd(&["demos", "--store", "http://127.0.0.1:1", "ls"]);
    assert_eq!(down.status.code(), Some(1));
    assert!(
        text(&down.stderr).contains("127.0.0.1:1"),
        "{}",
        text(&down.stderr)
    );
    let data = dir.join("data");
    let d = data.to_str().unwrap();
    let busy = pofd(&["demo-store", "--data", d, "--check"]);
    assert_eq!(
        busy.status.code(),
        Some(1),
        "a running store's file is not checked"
    );
    server.kill().ok();
    server.wait().ok();
    // Offline, the store's file checks intact (what it held after the removal above).
    let check = pofd(&["demo-store", "--data", d, "--check"]);
    assert!(check.status.success(), "{}", text(&check.stderr));
    assert!(
        text(&check.stdout).contains("all intact"),
        "{}",
        text(&check.stdout)
    );
    let nothing = pofd(&[
        "demo-store",
        "--data",
        dir.join("none").to_str().unwrap(),
        "--check",
    ]);
    assert_eq!(nothing.status.code(), Some(1));
    assert!(
        text(&nothing.stderr).contains("holds no store"),
        "{}",
        text(&nothing.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// DDPGfD (as DQfD) refuses, before training, a demonstration whose spaces do not fit the
/// env and a replay memory the demonstration would fill, each error naming what is wrong.
#[test]
fn an_off_policy_run_refuses_a_demonstration_that_does_not_fit_and_a_memory_it_fills() {
    let dir = std::env::temp_dir().join(format!("pofd-offpolicy-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("run");
    let cartpole = &pofd_e2e::builtin_cartpole_demo();
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--preset",
            "hopper-sparse",
            "--algo",
            "ddpgfd",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        pofd(&args)
    };
    let wrong = train(&["--demos", cartpole]);
    assert!(!wrong.status.success(), "{}", text(&wrong.stderr));
    let err = text(&wrong.stderr);
    assert!(
        err.contains("observation size 4, but Hopper-v4 has 11"),
        "{err}"
    );
    assert!(!out.join("metrics.jsonl").exists());

    // The builtin Hopper demonstration is 272 steps; a memory of 260 leaves no room.
    let config = dir.join("small.toml");
    std::fs::write(&config, "[replay]\ncapacity = 260\n").unwrap();
    let full = train(&["--config", config.to_str().unwrap()]);
    assert!(!full.status.success(), "{}", text(&full.stderr));
    let err = text(&full.stderr);
    assert!(
        err.contains("replay.capacity (260) must exceed the demonstration's 272 transitions"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
