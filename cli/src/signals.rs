//! How pofd's commands notice that they should stop, and how they say they did.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Resolves on Ctrl-C (SIGINT) or SIGTERM, whichever comes first.
pub async fn interrupted() {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate()).expect("SIGTERM handler");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

/// Set by SIGINT or SIGTERM, or, with `supervised`, when the process that started this one
/// is gone (so a killed supervisor never leaves orphans behind).
pub fn shutdown_flag(supervised: bool) -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("signal runtime");
        rt.block_on(stopped(supervised));
        f.store(true, Ordering::Relaxed);
    });
    flag
}

/// How often a supervised process looks for its parent.
const PARENT_POLL: Duration = Duration::from_millis(200);

/// Resolves on Ctrl-C or SIGTERM, or, with `supervised`, once the process that started this
/// one is gone (even SIGKILLed, it leaves no orphan behind).
pub async fn stopped(supervised: bool) {
    let parent = std::os::unix::process::parent_id();
    let orphaned = async {
        loop {
            tokio::time::sleep(PARENT_POLL).await;
            if supervised && std::os::unix::process::parent_id() != parent {
                return;
            }
        }
    };
    tokio::select! {
        _ = interrupted() => {}
        _ = orphaned => {}
    }
}

/// A command stopped on purpose (Ctrl-C, SIGTERM) before its end: `pofd` exits 130, as a
/// shell reports a program that SIGINT ended, with this saying how to carry on.
#[derive(Debug)]
pub struct Stopped(pub String);

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Stopped {}

/// Output to a pipe whose reader has gone (`pofd demos ls | head`): the process ends at once
/// and quietly with 141, as a program that SIGPIPE ended, instead of a panic's backtrace.
pub fn quiet_on_closed_stdout() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info.payload_as_str().unwrap_or_default();
        if message.contains("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(141);
        }
        report(info);
    }));
}
