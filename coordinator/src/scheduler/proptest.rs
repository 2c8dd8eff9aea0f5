//! A property test of the scheduler and the store together: random interleavings of leases,
//! results (on time, late, resent after a reconnect), disconnects, lease expiries and
//! coordinator restarts over the same data dir, from a seeded generator so a failing case can
//! be replayed (`HEMIFARM_PROP_SEED`, `HEMIFARM_PROP_CASES`). Every other case is a job of four
//! frames dispatched in chunks of two (`scheduler::locality`), so the chunk rule meets the same
//! faults. After each case the job is driven to the end by one fresh worker and the properties
//! are checked:
//!
//! 1. the job ends `done`: no tile is lost;
//! 2. every tile is acknowledged as accepted at most once over the whole case (done exactly
//!    once), and its stored bytes are those of the first result accepted for it, or (if the
//!    acknowledgement was lost to a restart) of a result that was delivered for that tile;
//! 3. every stored tile passes its checksum.
//!
//! Each result's pixels encode its attempt id, so any two deliveries have different bytes.

use crate::job::FrameState;
use crate::scheduler::testkit::*;
use std::collections::HashMap;
use tokio::sync::mpsc::UnboundedReceiver;

/// splitmix64: small, seedable, and enough to spread operations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A fake worker: its session on the current farm (if connected) and the tiles it holds.
struct FakeWorker {
    name: String,
    session: Option<u64>,
    rx: Option<UnboundedReceiver<CoordinatorMessage>>,
    held: Vec<Assignment>,
}

/// What the case saw: results delivered and acknowledgements received, per attempt.
#[derive(Default)]
struct Log {
    /// attempt → (tile, bytes) of every result delivered.
    delivered: HashMap<u64, (u32, Vec<u8>)>,
    /// tile → attempts acknowledged as accepted, in the order the acks were read.
    accepted: HashMap<u32, Vec<u64>>,
}

/// A result whose bytes say which attempt made it.
fn result_of(a: &Assignment) -> TileResult {
    let mut r = result_for(a);
    let v = ((a.attempt_id % 100_003) as f32 + 1.0).to_le_bytes();
    r.pixels = v.repeat(r.pixels.len() / 4).into();
    r
}

fn drain(rx: &mut UnboundedReceiver<CoordinatorMessage>, held: &mut Vec<Assignment>, log: &mut Log) {
    while let Ok(m) = rx.try_recv() {
        match m.msg {
            Some(coordinator_message::Msg::Assignment(a)) => held.push(a),
            Some(coordinator_message::Msg::Ack(a)) if a.accepted => {
                let tile = log.delivered.get(&a.attempt_id).map(|d| d.0).expect("an ack for an attempt never delivered");
                log.accepted.entry(tile).or_default().push(a.attempt_id);
            }
            Some(coordinator_message::Msg::Cancel(c)) => held.retain(|a| a.attempt_id != c.attempt_id),
            _ => {}
        }
    }
}

fn connect(f: &Fixture, w: &mut FakeWorker, resend: bool) {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let info = WorkerInfo { worker_id: w.name.clone(), hostname: "prop".into(), version: "prop".into(), slots: 2, peer: "prop".into() };
    let unacked: Vec<u64> = if resend { w.held.iter().map(|a| a.attempt_id).collect() } else { Vec::new() };
    w.session = Some(f.farm.sched.connect(info, tx, &unacked));
    w.rx = Some(rx);
}

/// One case of `steps` random operations on a one-frame job, or (`chunked`) a job of four frames
/// in chunks of two; panics with the seed if a property fails.
fn run_case(seed: u64, steps: usize, chunked: bool) -> (usize, usize) {
    let mut rng = Rng(seed);
    let mut f = fixture("prop", Duration::from_millis(1));
    let chunk = if chunked { 2 } else { 1 };
    f.farm.sched.set_frame_chunk(chunk);
    // 16 items either way: 32×32 in 8×8 tiles, or four frames of 16×16.
    let id = if chunked { f.frames_job(&[0, 1, 2, 3], 16) } else { f.job(0, 32) };
    let mut log = Log::default();
    let mut workers: Vec<FakeWorker> =
        (0..3).map(|i| FakeWorker { name: format!("w{i}"), session: None, rx: None, held: Vec::new() }).collect();
    // Receivers of sessions on earlier farms: their late acks still count.
    let mut old_rx: Vec<UnboundedReceiver<CoordinatorMessage>> = Vec::new();
    let mut restarts = 0;
    for _ in 0..steps {
        let w = rng.below(workers.len());
        let op = rng.below(100);
        let wk = &mut workers[w];
        if let Some(rx) = wk.rx.as_mut() {
            drain(rx, &mut wk.held, &mut log);
        }
        match op {
            // Connect (a reconnecting worker resends what it holds half the time).
            0..=14 if wk.session.is_none() => connect(&f, wk, rng.below(2) == 0),
            // Deliver one held tile, to whatever session the worker has now.
            0..=54 if !wk.held.is_empty() => {
                let a = wk.held.remove(rng.below(wk.held.len()));
                let r = result_of(&a);
                log.delivered.insert(a.attempt_id, (a.tile_index, r.pixels.to_vec()));
                if let Some(s) = wk.session {
                    f.farm.sched.on_result(s, r);
                } else {
                    // Not connected: it keeps the tile to resend later.
                    wk.held.push(a);
                }
            }
            // Drop a held tile without delivering it (the worker lost it).
            55..=59 if !wk.held.is_empty() => {
                wk.held.remove(rng.below(wk.held.len()));
            }
            60..=69 => {
                if let Some(s) = wk.session.take() {
                    f.farm.sched.disconnect(s);
                    old_rx.extend(wk.rx.take());
                }
            }
            70..=79 => {
                std::thread::sleep(Duration::from_millis(2));
                f.farm.sched.expire_leases();
            }
            80..=83 => {
                for wk in workers.iter_mut() {
                    wk.session = None;
                    old_rx.extend(wk.rx.take());
                }
                // A stitch the old farm started must end before the new farm stitches the
                // same file (one coordinator per data dir: a real restart has no overlap).
                let _ = f.rt.block_on(f.farm.store.barrier());
                let t = Instant::now();
                while t.elapsed() < Duration::from_secs(5) && {
                    std::thread::sleep(Duration::from_millis(2));
                    // Frames whose tiles are all durable but which are not written yet (with
                    // several frames, a frame is stitched while the job still runs).
                    let s = f.status(&id);
                    s.frames.list.iter().any(|fr| fr.state == FrameState::Stitching) && !s.state.is_terminal()
                } {}
                f.restart();
                f.farm.sched.set_frame_chunk(chunk);
                restarts += 1;
            }
            _ => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    // Drive to the end with every old session gone and one fresh worker.
    for wk in workers.iter_mut() {
        if let Some(s) = wk.session.take() {
            f.farm.sched.disconnect(s);
        }
        old_rx.extend(wk.rx.take());
    }
    std::thread::sleep(Duration::from_millis(2));
    f.farm.sched.expire_leases();
    let mut fin = FakeWorker { name: "finisher".into(), session: None, rx: None, held: Vec::new() };
    connect(&f, &mut fin, false);
    let t = Instant::now();
    while f.status(&id).state != JobState::Done {
        assert!(t.elapsed() < Duration::from_secs(20), "seed {seed}: the job never finished: {:?}", f.status(&id));
        drain(fin.rx.as_mut().unwrap(), &mut fin.held, &mut log);
        for a in std::mem::take(&mut fin.held) {
            let r = result_of(&a);
            log.delivered.insert(a.attempt_id, (a.tile_index, r.pixels.to_vec()));
            f.farm.sched.on_result(fin.session.unwrap(), r);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = f.rt.block_on(f.farm.store.barrier());
    std::thread::sleep(Duration::from_millis(5));
    drain(fin.rx.as_mut().unwrap(), &mut fin.held, &mut log);
    for rx in old_rx.iter_mut() {
        drain(rx, &mut Vec::new(), &mut log);
    }

    let stored = f.stored_tiles(&id);
    let total = f.status(&id).tiles.total as usize;
    assert_eq!(stored.len(), total, "seed {seed}: {} of {total} tiles stored", stored.len());
    for (idx, bytes) in &stored {
        let acked = log.accepted.get(idx).cloned().unwrap_or_default();
        assert!(acked.len() <= 1, "seed {seed}: tile {idx} accepted {} times: {acked:?}", acked.len());
        match acked.first() {
            Some(a) => assert!(log.delivered[a].1 == *bytes, "seed {seed}: tile {idx} stored other bytes than its accepted attempt {a}"),
            None => assert!(
                log.delivered.values().any(|(t, b)| t == idx && b == bytes),
                "seed {seed}: tile {idx} stored bytes no worker delivered for it"
            ),
        }
    }
    (restarts, log.delivered.len())
}

#[test]
fn random_interleavings_end_with_every_tile_done_once_with_its_first_accepted_bytes() {
    let seed: u64 = std::env::var("HEMIFARM_PROP_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(11);
    let cases: u64 = std::env::var("HEMIFARM_PROP_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(24);
    let (mut restarts, mut results) = (0, 0);
    for case in 0..cases {
        let (r, n) = run_case(seed.wrapping_mul(1_000_003).wrapping_add(case), 150, case % 2 == 1);
        restarts += r;
        results += n;
    }
    eprintln!("{cases} cases from seed {seed}: {restarts} restarts, {results} results delivered, every property held");
    assert!(restarts > 0, "no case restarted the coordinator: the test proves less than it says");
}
