//! The iceoryx2 transport with real shared memory, one test per pitfall of STACK.md. Each test
//! uses its own run id, so they can run at once.

use std::time::{Duration, Instant};

use pofd_transport::shm::{CHUNK_BUFFER, ShmChunkRx, ShmChunkTx, ShmWeightsRx, ShmWeightsTx};
use pofd_transport::{ChunkRx, ChunkTx, WeightsRx, WeightsTx};

fn run(name: &str) -> String {
    format!("t{}-{name}", std::process::id())
}

fn collect(rx: &mut ShmChunkRx, timeout: Duration) -> Vec<Vec<u8>> {
    let mut got = Vec::new();
    rx.recv(timeout, &mut |c| got.push(c.to_vec())).unwrap();
    got
}

#[test]
fn a_chunk_sent_before_the_learner_listens_reaches_nobody_and_says_so() {
    let run = run("early");
    let mut tx = ShmChunkTx::open(&run, 0, 4096).unwrap();
    assert_eq!(tx.send(b"lost").unwrap(), 0, "no subscriber yet");
    let mut rx = ShmChunkRx::open(&run).unwrap();
    assert_eq!(tx.send(b"kept").unwrap(), 1);
    assert_eq!(collect(&mut rx, Duration::from_secs(1)), [b"kept".to_vec()]);
}

#[test]
fn waiting_with_nothing_sent_lasts_the_whole_timeout_and_a_send_wakes_it() {
    let run = run("wait");
    let mut rx = ShmChunkRx::open(&run).unwrap();
    let t0 = Instant::now();
    assert!(collect(&mut rx, Duration::from_millis(50)).is_empty());
    assert!(
        t0.elapsed() >= Duration::from_millis(50),
        "an early wake-up is not a chunk"
    );
    let run2 = run.clone();
    let sender = std::thread::spawn(move || {
        let mut tx = ShmChunkTx::open(&run2, 1, 4096).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        let reached = tx.send(b"wake").unwrap();
        // A publisher's unread samples go with it: stay until the learner has read.
        std::thread::sleep(Duration::from_millis(500));
        reached
    });
    let got = collect(&mut rx, Duration::from_secs(5));
    assert_eq!(sender.join().unwrap(), 1);
    assert_eq!(got, [b"wake".to_vec()]);
}

#[test]
fn a_learner_that_stops_reading_never_blocks_an_actor_and_keeps_the_newest() {
    let run = run("full");
    let mut rx = ShmChunkRx::open(&run).unwrap();
    let mut tx = ShmChunkTx::open(&run, 0, 4096).unwrap();
    let t0 = Instant::now();
    for i in 0..(3 * CHUNK_BUFFER as u32) {
        assert_eq!(tx.send(&i.to_le_bytes()).unwrap(), 1);
    }
    assert!(t0.elapsed() < Duration::from_secs(5), "never blocked");
    let got: Vec<u32> = collect(&mut rx, Duration::from_secs(1))
        .iter()
        .map(|b| u32::from_le_bytes(b[..4].try_into().unwrap()))
        .collect();
    let expected: Vec<u32> = (2 * CHUNK_BUFFER as u32..3 * CHUNK_BUFFER as u32).collect();
    assert_eq!(got, expected, "the oldest were overwritten");
}

#[test]
fn a_chunk_larger_than_the_initial_segment_still_goes_through() {
    let run = run("grow");
    let mut rx = ShmChunkRx::open(&run).unwrap();
    let mut tx = ShmChunkTx::open(&run, 0, 1024).unwrap();
    let big: Vec<u8> = (0..3_000_000u32).map(|i| (i % 251) as u8).collect();
    assert_eq!(tx.send(&big).unwrap(), 1);
    assert_eq!(tx.send(b"small").unwrap(), 1);
    let got = collect(&mut rx, Duration::from_secs(1));
    assert_eq!(got.len(), 2);
    assert!(got[0] == big);
}

#[test]
fn a_late_actor_gets_the_newest_weights_once_the_learner_refreshes() {
    let run = run("late");
    let mut tx = ShmWeightsTx::open(&run, 1024).unwrap();
    let mut early = ShmWeightsRx::open(&run, 0).unwrap();
    tx.publish(b"v1").unwrap();
    tx.publish(b"v2").unwrap();
    assert_eq!(early.newest().unwrap().as_deref(), Some(&b"v2"[..]));
    assert_eq!(early.newest().unwrap(), None, "nothing newer");
    let mut late = ShmWeightsRx::open(&run, 1).unwrap();
    tx.refresh().unwrap();
    assert_eq!(late.newest().unwrap().as_deref(), Some(&b"v2"[..]));
}

#[test]
fn two_runs_on_one_host_never_mix() {
    let (a, b) = (run("mix-a"), run("mix-b"));
    let mut rx_a = ShmChunkRx::open(&a).unwrap();
    let mut rx_b = ShmChunkRx::open(&b).unwrap();
    let mut tx_b = ShmChunkTx::open(&b, 0, 1024).unwrap();
    tx_b.send(b"for b").unwrap();
    assert!(collect(&mut rx_a, Duration::from_millis(20)).is_empty());
    assert_eq!(
        collect(&mut rx_b, Duration::from_secs(1)),
        [b"for b".to_vec()]
    );
    assert!(ShmChunkRx::open("bad/run").is_err());
}

/// Child mode: open a node and wait to be killed.
#[test]
fn stale_resources_of_a_killed_process_are_removed() {
    if std::env::var("POFD_SHM_CHILD").is_ok() {
        let run = std::env::var("POFD_SHM_CHILD").unwrap();
        let _tx = ShmChunkTx::open(&run, 9, 1024).unwrap();
        println!("ready");
        std::thread::sleep(Duration::from_secs(60));
        return;
    }
    let run = run("stale");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "stale_resources_of_a_killed_process_are_removed",
            "--nocapture",
        ])
        .env("POFD_SHM_CHILD", &run)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    while !line.contains("ready") {
        line.clear();
        assert!(std::io::BufRead::read_line(&mut out, &mut line).unwrap() > 0);
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let removed = pofd_transport::shm::remove_stale().unwrap();
    assert!(removed >= 1, "the killed child's node is dead and cleaned");
    // The run's services work again for new processes.
    let mut rx = ShmChunkRx::open(&run).unwrap();
    let mut tx = ShmChunkTx::open(&run, 9, 1024).unwrap();
    assert_eq!(tx.send(b"after").unwrap(), 1);
    assert_eq!(collect(&mut rx, Duration::from_secs(1)).len(), 1);
}
