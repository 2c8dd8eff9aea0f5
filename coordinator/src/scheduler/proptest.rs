//! Property tests of the scheduler on the `proptest` crate (generated cases; a failing one is
//! shrunk to a minimal one and printed). `HEMIFARM_PROP_CASES` sets the cases per property
//! (default 24).
//!
//! **Interleavings**, the scheduler and the store together: generated sequences of leases,
//! results (on time, late, resent after a reconnect), disconnects, lease expiries and
//! coordinator restarts over the same data dir. Half the cases are a job of four frames
//! dispatched in chunks of two (`scheduler::locality`), so the chunk rule meets the same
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
//!
//! **Fair share** ([`super::fairshare`]): two owners flood the queue of a farm of one-slot
//! workers whose tiles take a generated, per-owner time, on a simulated clock (each result is
//! delivered at its tile's simulated end). The properties:
//!
//! 4. over every minute of simulated time (windows every 10 s), each owner's share of the
//!    slot-time is its weight's share within 10% of it; the slot count is a multiple of the
//!    weights' sum, so each share is a whole number of slots;
//! 5. a one-tile job submitted at a generated moment is the first tile its owner is handed
//!    afterwards, within two of the longest tile times: never starved behind a job of
//!    thousands of tiles.

use crate::job::FrameState;
use crate::scheduler::testkit::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use tokio::sync::mpsc::UnboundedReceiver;

/// One generated operation: (which of the three workers, what it does 0..100, a pick among the
/// tiles it holds).
type Op = (usize, u32, u16);

/// Cases per property: `HEMIFARM_PROP_CASES` (default 24).
fn config() -> Config {
    let cases = std::env::var("HEMIFARM_PROP_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(24);
    // No regression file: the runner is built by hand, so it does not know its source path.
    Config { cases, failure_persistence: None, ..Config::default() }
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
    let info = WorkerInfo { slots: 2, ..WorkerInfo::in_process(w.name.clone()) };
    let unacked: Vec<u64> = if resend { w.held.iter().map(|a| a.attempt_id).collect() } else { Vec::new() };
    w.session = Some(f.farm.sched.connect(info, tx, &unacked));
    w.rx = Some(rx);
}

/// One case: `ops` on a one-frame job, or (`chunked`) a job of four frames in chunks of two;
/// panics if a property fails. Returns (restarts, results delivered).
fn run_case(ops: &[Op], chunked: bool) -> (usize, usize) {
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
    for &(w, op, pick) in ops {
        let pick = pick as usize;
        let wk = &mut workers[w];
        if let Some(rx) = wk.rx.as_mut() {
            drain(rx, &mut wk.held, &mut log);
        }
        match op {
            // Connect (a reconnecting worker resends what it holds half the time).
            0..=14 if wk.session.is_none() => connect(&f, wk, pick % 2 == 0),
            // Deliver one held tile, to whatever session the worker has now.
            0..=54 if !wk.held.is_empty() => {
                let a = wk.held.remove(pick % wk.held.len());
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
                wk.held.remove(pick % wk.held.len());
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
        assert!(t.elapsed() < Duration::from_secs(20), "the job never finished: {:?}", f.status(&id));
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
    assert_eq!(stored.len(), total, "{} of {total} tiles stored", stored.len());
    for (idx, bytes) in &stored {
        let acked = log.accepted.get(idx).cloned().unwrap_or_default();
        assert!(acked.len() <= 1, "tile {idx} accepted {} times: {acked:?}", acked.len());
        match acked.first() {
            Some(a) => assert!(log.delivered[a].1 == *bytes, "tile {idx} stored other bytes than its accepted attempt {a}"),
            None => {
                assert!(log.delivered.values().any(|(t, b)| t == idx && b == bytes), "tile {idx} stored bytes no worker delivered for it")
            }
        }
    }
    (restarts, log.delivered.len())
}

#[test]
fn random_interleavings_end_with_every_tile_done_once_with_its_first_accepted_bytes() {
    let (restarts, results) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let ops = prop::collection::vec((0..3usize, 0..100u32, any::<u16>()), 1..150);
    let mut runner = TestRunner::new(config());
    let outcome = runner.run(&(ops, any::<bool>()), |(ops, chunked)| {
        let (r, n) = run_case(&ops, chunked);
        restarts.fetch_add(r, Ordering::Relaxed);
        results.fetch_add(n, Ordering::Relaxed);
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
    let (restarts, results) = (restarts.into_inner(), results.into_inner());
    eprintln!("{} cases: {restarts} restarts, {results} results delivered, every property held", runner.config().cases);
    assert!(restarts > 0, "no case restarted the coordinator: the test proves less than it says");
}

/// Simulated milliseconds.
type Ms = u64;

/// A fair-share case: weights, workers per weight unit, each owner's tile time, and when (and
/// for which owner) the one-tile job comes.
#[derive(Clone, Debug)]
struct ShareCase {
    weights: [u32; 2],
    slots_per_weight: u32,
    tile_ms: [Ms; 2],
    small_at: Ms,
    small_owner: usize,
}

const OWNERS: [&str; 2] = ["alice", "bob"];
const SIM_MS: Ms = 180_000;
const WINDOW_MS: Ms = 60_000;

fn share_case() -> impl Strategy<Value = ShareCase> {
    // Tile times well under the window, as a farm's tiles are (ms to a few s): a slot changes
    // owner only when its tile ends, so with tiles of a sixth of the window (as first generated)
    // no non-preemptive scheduler keeps every minute within 10% (proptest found 11%).
    ([1..=3u32, 1..=3u32], 2..=3u32, [500..=3_000u64, 500..=3_000u64], 10_000..=150_000u64, 0..2usize).prop_map(
        |(weights, slots_per_weight, tile_ms, small_at, small_owner)| ShareCase {
            weights,
            slots_per_weight,
            tile_ms,
            small_at,
            small_owner,
        },
    )
}

/// A tile's simulated time: its owner's, up to half again by its attempt id (random bits).
fn tile_time(base: Ms, attempt: u64) -> Ms {
    base + attempt % (base / 2)
}

/// Runs one fair-share case; the error says which property failed.
fn run_share_case(c: &ShareCase) -> Result<(), TestCaseError> {
    let f = fixture("share", Duration::from_secs(600));
    f.farm
        .sched
        .set_shares(crate::scheduler::Shares::parse(&[format!("alice={}", c.weights[0]), format!("bob={}", c.weights[1])]).unwrap());
    // Both owners flood the queue: more tiles than the farm can render in the simulated time.
    let mut owner_of: HashMap<String, usize> = HashMap::new();
    for _ in 0..2 {
        for (o, name) in OWNERS.iter().enumerate() {
            owner_of.insert(f.owned_job(name, 320, 320), o);
        }
    }
    let n = (c.weights[0] + c.weights[1]) * c.slots_per_weight;
    // (simulated end, worker, assignment, start) of every tile being rendered.
    let mut rendering: Vec<(Ms, usize, Assignment, Ms)> = Vec::new();
    let mut workers: Vec<(u64, UnboundedReceiver<CoordinatorMessage>)> = Vec::new();
    let longest = c.tile_ms.iter().max().unwrap() * 3 / 2;
    for i in 0..n as usize {
        workers.push(f.worker(&format!("w{i}")));
        let a = assignment(&mut workers[i].1);
        rendering.push((tile_time(c.tile_ms[owner_of[&a.job_id]], a.attempt_id), i, a, 0));
    }
    // (owner, start, end) of every tile rendered.
    let mut spans: Vec<(usize, Ms, Ms)> = Vec::new();
    let mut small: Option<String> = None;
    let mut small_leased = None;
    loop {
        let k = (0..rendering.len()).min_by_key(|&k| rendering[k].0).unwrap();
        let (end, w, a, start) = rendering.swap_remove(k);
        if small.is_none() && end >= c.small_at {
            small = Some(f.owned_job(OWNERS[c.small_owner], 8, 8));
            owner_of.insert(small.clone().unwrap(), c.small_owner);
        }
        let owner = owner_of[&a.job_id];
        spans.push((owner, start, end.min(SIM_MS)));
        if end >= SIM_MS {
            break;
        }
        f.farm.sched.on_result(workers[w].0, result_for(&a));
        let next = assignment(&mut workers[w].1);
        let o = owner_of[&next.job_id];
        if small.is_some() && small_leased.is_none() && o == c.small_owner {
            prop_assert_eq!(
                Some(&next.job_id),
                small.as_ref(),
                "the first tile of owner {} after the one-tile job was another job's",
                OWNERS[o]
            );
            small_leased = Some(end);
        }
        rendering.push((end + tile_time(c.tile_ms[o], next.attempt_id), w, next, end));
    }
    let waited = small_leased.map(|t| t - c.small_at);
    prop_assert!(waited.is_some_and(|w| w <= 2 * longest), "the one-tile job waited {waited:?} ms (longest tile {longest} ms)");
    for from in (0..=SIM_MS - WINDOW_MS).step_by(10_000) {
        let to = from + WINDOW_MS;
        let mut held = [0u64; 2];
        for &(o, s, e) in &spans {
            held[o] += e.min(to).saturating_sub(s.max(from));
        }
        for o in 0..2 {
            let share = held[o] as f64 / (held[0] + held[1]) as f64;
            let want = c.weights[o] as f64 / (c.weights[0] + c.weights[1]) as f64;
            prop_assert!(
                (share - want).abs() <= 0.1 * want,
                "{} held {share:.3} of the slot-time in {from}..{to} ms, its share is {want:.3}",
                OWNERS[o]
            );
        }
    }
    Ok(())
}

#[test]
fn owners_get_their_weighted_share_every_minute_and_a_one_tile_job_is_not_starved() {
    let mut runner = TestRunner::new(config());
    if let Err(e) = runner.run(&share_case(), |c| run_share_case(&c)) {
        panic!("{e}");
    }
}
