//! What the process-level tests share.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// Starts `pofd demo-store` on 127.0.0.1:0 with extra flags; returns it and its URL (read
/// from the line it prints when listening).
pub fn spawn_store(data: &std::path::Path, extra: &[&str]) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pofd"))
        .args([
            "demo-store",
            "--listen",
            "127.0.0.1:0",
            "--data",
            data.to_str().unwrap(),
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("pofd demo-store starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .split_whitespace()
        .find(|w| w.starts_with("127.0.0.1:"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .trim_end_matches(',')
        .to_string();
    (child, format!("http://{addr}"))
}
