//! How pofd's commands notice that they should stop.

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
        rt.block_on(interrupted());
        f.store(true, Ordering::Relaxed);
    });
    if supervised {
        let parent = std::os::unix::process::parent_id();
        let f = flag.clone();
        std::thread::spawn(move || {
            while std::os::unix::process::parent_id() == parent {
                std::thread::sleep(Duration::from_millis(200));
            }
            f.store(true, Ordering::Relaxed);
        });
    }
    flag
}
