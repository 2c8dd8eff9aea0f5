//! Spot re-renders (`serve --verify-fraction F`): what catches a worker that returns wrong but
//! plausible pixels, which no value check can (docs/RELIABILITY.md, "The worker trust model").
//!
//! A tile's pixels depend only on its scene, settings and (frame, pass, rect)
//! (docs/ARCHITECTURE.md invariant 1), so two honest workers return the same bits for it and a
//! comparison is exact, with no tolerance to hide a lie in. For a fraction `F` of a job's
//! tiles — chosen from the job's id, its seed and the tile index ([`chosen`]), so a restarted
//! coordinator picks the same ones — the first accepted result is not stored: its SHA-256 is
//! kept as a *vote*, the worker is told it may forget the tile, and the tile is queued again
//! for a worker of another credential (dispatch skips the tile for every credential that has
//! voted on it: [`Verify::excludes`]). A tile lands when two credentials' votes agree, with the
//! bytes of the second; a credential whose vote the agreed bits contradict is blocklisted: its
//! sessions end and it may not connect again (until the coordinator restarts). When the first
//! two votes differ, both workers are named in a log line, the `verify_mismatches` counter and
//! the job's attempt history, and the tile is rendered a third time, by a third credential, to
//! decide. [`MAX_VOTES`] votes with no two alike fail the job (the renderer is not
//! deterministic on these workers, or most of them lie: either way no tile may be trusted).
//!
//! A tile held for verification is not durable: after a restart it is simply rendered (and
//! verified) again. With one credential connected, a chosen tile waits until a second one is.

use super::{Scheduler, State, msg, ready_key};
use crate::job::{JobRt, JobState, TileState, now_unix};
use crate::lease::Lease;
use crate::logsafe::Short;
use hemifarm_proto::v1::{Ack, coordinator_message};
use sha2::{Digest, Sha256};
use std::collections::{HashMap, HashSet};

/// Renders of one tile with no two alike before its job fails.
pub const MAX_VOTES: usize = 3;

/// One render of a tile held for verification.
#[derive(Clone, Debug)]
struct Vote {
    /// The identity that rendered it (`Credential::key`).
    key: String,
    attempt: u64,
    digest: [u8; 32],
}

/// The farm's open verifications and its blocklist.
#[derive(Debug, Default)]
pub(super) struct Verify {
    /// Votes by job id, then tile index.
    open: HashMap<String, HashMap<u32, Vec<Vote>>>,
    /// Identities whose render two others contradicted.
    blocklist: HashSet<String>,
}

/// What happens to a result that passed every other check.
#[derive(Debug, PartialEq, Eq)]
pub(super) enum Verdict {
    /// It is stored (not chosen, or two credentials agree on it).
    Land,
    /// It is a vote; the tile goes to another credential (or its job failed).
    Held,
}

/// Whether tile `idx` of `job` is re-rendered at `fraction`: the first 53 bits of
/// SHA-256(job id, seed, idx) as a number in [0, 1), below the fraction.
pub(super) fn chosen(job: &JobRt, idx: u32, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    let mut h = Sha256::new();
    h.update(job.id.as_bytes());
    h.update(job.settings.seed.to_le_bytes());
    h.update(idx.to_le_bytes());
    let d = h.finalize();
    let x = u64::from_le_bytes([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]]) >> 11;
    (x as f64) / ((1u64 << 53) as f64) < fraction
}

/// The SHA-256 of a result's pixels (the bits a vote compares).
pub(super) fn digest(pixels: &[u8]) -> [u8; 32] {
    Sha256::digest(pixels).into()
}

impl Verify {
    pub fn is_blocklisted(&self, key: &str) -> bool {
        self.blocklist.contains(key)
    }

    /// Whether identity `key` may not render tile `idx` of job `job` (it has voted on it).
    fn excludes(&self, job: &str, idx: u32, key: &str) -> bool {
        self.open.get(job).and_then(|t| t.get(&idx)).is_some_and(|votes| votes.iter().any(|v| v.key == key))
    }

    /// Whether every queued tile of `job` is one `key` has voted on (and there is one): the job
    /// has nothing for that worker now, as if it were barred.
    pub fn only_excluded(&self, job: &JobRt, key: &str) -> bool {
        if !self.open.contains_key(&job.id) {
            return false;
        }
        let mut any = false;
        for &i in &job.queue {
            if job.tiles[i as usize].state == TileState::Queued {
                if !self.excludes(&job.id, i, key) {
                    return false;
                }
                any = true;
            }
        }
        any
    }

    /// A job ended or was deleted: its open verifications go.
    pub fn forget_job(&mut self, job: &str) {
        self.open.remove(job);
    }
}

/// The next queued item of `job` for `worker_id` (identity `key`), as `locality::pick` chooses,
/// skipping tiles `key` has voted on (they stay queued, in their place).
pub(super) fn pick(v: &Verify, job: &mut JobRt, worker_id: &str, key: &str, order: super::locality::Order) -> Option<u32> {
    let mut skipped = Vec::new();
    // Each pick takes an item off the queue, so this ends.
    let got = loop {
        match super::locality::pick(job, worker_id, order) {
            Some(i) if v.excludes(&job.id, i, key) => skipped.push(i),
            other => break other,
        }
    };
    for &i in skipped.iter().rev() {
        job.queue.push_front(i);
    }
    got
}

impl Scheduler {
    /// Whether results of tile `idx` of job `job_id` are compared (`--verify-fraction`).
    pub(super) fn verifies(st: &State, job_id: &str, idx: u32) -> bool {
        st.jobs.get(job_id).is_some_and(|j| chosen(j, idx, st.trust.verify_fraction))
    }

    /// A checked result of a chosen tile (`digest` of its pixels; None: not chosen), on the
    /// session `session` that held `lease` under `attempt`: stored if a vote of another
    /// credential agrees, else held as a vote and the tile queued for another credential.
    pub(super) fn verify(&self, st: &mut State, session: u64, attempt: u64, lease: &Lease, digest: Option<[u8; 32]>) -> Verdict {
        let Some(digest) = digest else {
            return Verdict::Land;
        };
        let (job_id, idx) = (lease.job_id.clone(), lease.tile);
        let votes = st.verify.open.entry(job_id.clone()).or_default().entry(idx).or_default();
        if votes.iter().any(|v| v.digest == digest) {
            // Two credentials agree: the tile lands with these bits; whoever voted otherwise lied.
            let liars: Vec<Vote> = votes.iter().filter(|v| v.digest != digest).cloned().collect();
            self.close(st, &job_id, idx);
            self.metrics.tiles_verified.inc();
            tracing::info!(job = %Short(&job_id), tile = idx, attempt, worker = %Short(&lease.key), "tile verified: a second credential rendered the same bits");
            for l in liars {
                let why = format!("its render of tile {idx} of job {} (attempt {}) differs from two others'", Short(&job_id), l.attempt);
                self.blocklist(st, &l.key, &why);
            }
            return Verdict::Land;
        }
        votes.push(Vote { key: lease.key.clone(), attempt, digest });
        let n = votes.len();
        let voters: Vec<String> = votes.iter().map(|v| Short(&v.key).to_string()).collect();
        if n >= 2 {
            self.metrics.verify_mismatches.inc();
            let what = format!("verification mismatch: tile {idx} rendered differently by {}", voters.join(", "));
            tracing::warn!(job = %Short(&job_id), tile = idx, attempt, "{what}");
            self.record(lease, attempt, now_unix(), "mismatch", Some(what));
        }
        if n >= MAX_VOTES {
            let e = format!("tile {idx}: {n} renders by {} and no two alike (--verify-fraction)", voters.join(", "));
            self.close(st, &job_id, idx);
            self.finish(st, &job_id, JobState::Failed, Some(e));
            return Verdict::Held;
        }
        // Held: the worker may forget it (nothing is lost: until it lands the tile is queued).
        let reason = format!("held for verification by another worker ({n} of 2 agreeing renders)");
        self.send(st, session, msg(coordinator_message::Msg::Ack(Ack { attempt_id: attempt, accepted: true, reason })));
        if let Some(job) = st.jobs.get_mut(&job_id) {
            let tile = &mut job.tiles[idx as usize];
            if tile.state == TileState::Leased {
                job.running -= 1;
            }
            tile.state = TileState::Queued;
            job.queue.push_front(idx);
            st.ready.insert(ready_key(job));
        }
        Verdict::Held
    }

    fn close(&self, st: &mut State, job_id: &str, idx: u32) {
        if let Some(tiles) = st.verify.open.get_mut(job_id) {
            tiles.remove(&idx);
            if tiles.is_empty() {
                st.verify.open.remove(job_id);
            }
        }
    }

    /// Identity `key` rendered a tile two others contradicted: its sessions end (their leases
    /// are requeued) and it may not connect again.
    fn blocklist(&self, st: &mut State, key: &str, why: &str) {
        if !st.verify.blocklist.insert(key.to_string()) {
            return;
        }
        self.metrics.workers_blocklisted.inc();
        tracing::error!(worker = %Short(key), "worker blocklisted: {why}");
        let sessions: Vec<u64> = st.workers.iter().filter(|(_, w)| w.key == key).map(|(&s, _)| s).collect();
        for s in sessions {
            self.end_session(st, s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheduler::testkit::*;

    fn verifying(f: &Fixture, fraction: f64) {
        f.farm.sched.set_trust_limits(TrustLimits { verify_fraction: fraction, ..TrustLimits::default() });
    }

    /// Every assignment `rx` holds now.
    fn drain(rx: &mut tokio::sync::mpsc::UnboundedReceiver<CoordinatorMessage>) -> Vec<Assignment> {
        std::iter::from_fn(|| rx.try_recv().ok())
            .filter_map(|m| match m.msg {
                Some(coordinator_message::Msg::Assignment(a)) => Some(a),
                _ => None,
            })
            .collect()
    }

    /// Answers every assignment the sessions `ws` hold now with a good tile; how many there were.
    fn answer(f: &Fixture, ws: &mut [(u64, tokio::sync::mpsc::UnboundedReceiver<CoordinatorMessage>)]) -> usize {
        let mut n = 0;
        for (s, rx) in ws.iter_mut() {
            for a in drain(rx) {
                n += 1;
                f.farm.sched.on_result(*s, result_for(&a));
            }
        }
        n
    }

    #[test]
    fn the_choice_is_a_fraction_and_the_same_every_time() {
        let f = fixture("choice", Duration::from_secs(60));
        let id = f.job(0, 8);
        let st = f.farm.sched.lock();
        let job = &st.jobs[&id];
        let n = 10_000;
        let picked: Vec<u32> = (0..n).filter(|&i| chosen(job, i, 0.1)).collect();
        assert!((800..1200).contains(&picked.len()), "{} of {n} chosen at 0.1", picked.len());
        assert_eq!(picked, (0..n).filter(|&i| chosen(job, i, 0.1)).collect::<Vec<_>>());
        assert!((0..n).all(|i| chosen(job, i, 1.0) && !chosen(job, i, 0.0)));
    }

    #[test]
    fn at_fraction_zero_every_tile_is_rendered_once() {
        let f = fixture("verify-off", Duration::from_secs(60));
        verifying(&f, 0.0);
        let id = f.job(0, 16); // 4 tiles
        let mut ws = vec![f.worker("a"), f.worker("b")];
        let mut leased = 0;
        while f.status(&id).state != JobState::Done {
            leased += answer(&f, &mut ws);
            std::thread::sleep(Duration::from_millis(2));
        }
        assert_eq!(leased, 4, "F = 0 added attempts");
    }

    #[test]
    fn a_lying_worker_is_outvoted_and_blocklisted() {
        let f = fixture("verify-lie", Duration::from_secs(60));
        verifying(&f, 1.0);
        let id = f.job(0, 16); // 4 tiles
        let (liar, mut lrx) = f.worker("liar");
        let mut honest = vec![f.worker("h1"), f.worker("h2")];
        // The liar renders first: its tile is held, never stored, and goes to another credential.
        let a = assignment(&mut lrx);
        let mut wrong = result_for(&a);
        wrong.pixels = 0.5f32.to_le_bytes().repeat(wrong.pixels.len() / 4).into();
        f.farm.sched.on_result(liar, wrong);
        let k = ack(&mut lrx);
        assert!(k.accepted && k.reason.contains("verification"), "{k:?}");
        let mut leased = 1;
        while f.status(&id).state != JobState::Done {
            leased += answer(&f, &mut honest);
            // The liar gets no more work once outvoted (its channel is dropped).
            assert!(drain(&mut lrx).iter().all(|b| b.tile_index != a.tile_index), "the liar got its own tile back");
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(f.farm.sched.workers().iter().all(|w| w.id != "liar"), "the liar is still connected");
        assert!(f.stored_tiles(&id).iter().all(|(_, px)| px.iter().all(|&b| b == 0)), "the lie was stored");
        // 4 tiles twice by the honest pair, plus the liar's and the deciding render.
        assert_eq!(leased, 4 * 2 + 1, "renders");
        assert_eq!(f.farm.metrics.workers_blocklisted.get(), 1);
        assert_eq!(f.farm.metrics.verify_mismatches.get(), 1);
        // It may not come back, under any worker id of its credential.
        let (tx, _rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo::in_process("liar".into());
        let e = f.farm.sched.connect_as(info, Credential::in_process("liar"), tx, &[]).unwrap_err().to_string();
        assert!(e.contains("blocklisted"), "{e}");
    }
}
