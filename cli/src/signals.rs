//! How pofd's commands notice that they should stop.

/// Resolves on Ctrl-C (SIGINT) or SIGTERM, whichever comes first.
pub async fn interrupted() {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate()).expect("SIGTERM handler");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}
