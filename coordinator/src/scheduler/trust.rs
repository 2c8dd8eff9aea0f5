//! What the scheduler does not take on a worker's word (docs/RELIABILITY.md, "The worker trust
//! model"):
//!
//! - **A lease is its session's.** Results, progress and errors about an attempt count only on
//!   the session that holds its lease ([`Scheduler::holds`]); a session of the same identity
//!   and worker id may take over a lease its broken stream lost (a reconnect). Anything else
//!   is refused ([`Scheduler::refuse`]), counted, and logged at most once a second. Attempt ids
//!   are 64 random bits from the OS ([`new_attempt`]), so a lost lease cannot be guessed either.
//! - **Caps per credential**: sessions and slots ([`TrustLimits`]), checked when a session
//!   opens, so a flood of hellos is refused for the price of a hash lookup.
//! - **Slow start**: a remote credential that has not yet delivered an accepted (durable) tile
//!   holds at most one lease at a time over all its sessions ([`Scheduler::on_trial`]), so
//!   hellos of any number of slots under a new credential take one tile from the farm, not
//!   thousands; its first durable tile lifts the limit for the coordinator's life. The
//!   process's own workers ([`Credential::is_own`]) are exempt, and so is a shared credential
//!   (a one-token farm): all its workers are one credential, which the first of them proves.
//! - **Leases end** ([`TrustLimits::max_lease`]): a lease lasts at most the longer of a floor and
//!   [`LEASE_TIME_FACTOR`] times the slowest tile of its job the farm has measured (lease to
//!   accepted result, on the coordinator's clock), heartbeats or not.

use super::{Scheduler, State, msg};
use crate::credentials::Credential;
use crate::lease::Lease;
use crate::logsafe::{Short, Throttle};
use hemifarm_proto::v1::{Ack, coordinator_message};
use std::time::Duration;

/// A lease may last this many times the slowest measured tile of its job (above the floor).
pub const LEASE_TIME_FACTOR: u32 = 8;
/// `serve --max-lease-secs` by default: one hour.
pub const DEFAULT_MAX_LEASE_SECS: f64 = 3600.0;
/// `serve --max-sessions-per-credential` by default.
pub const DEFAULT_MAX_SESSIONS_PER_CREDENTIAL: u32 = 256;
/// `serve --max-slots-per-credential` by default.
pub const DEFAULT_MAX_SLOTS_PER_CREDENTIAL: u32 = 16_384;

/// The farm's limits on what one credential may hold.
#[derive(Clone, Copy, Debug)]
pub struct TrustLimits {
    pub max_sessions_per_credential: u32,
    pub max_slots_per_credential: u32,
    /// The shortest maximum lease (`--max-lease-secs`).
    pub max_lease_floor: Duration,
    /// The fraction of accepted tiles rendered again by another credential and compared bit
    /// for bit (`--verify-fraction`, [`super::verify`]); 0: none.
    pub verify_fraction: f64,
}

impl Default for TrustLimits {
    fn default() -> Self {
        TrustLimits {
            max_sessions_per_credential: DEFAULT_MAX_SESSIONS_PER_CREDENTIAL,
            max_slots_per_credential: DEFAULT_MAX_SLOTS_PER_CREDENTIAL,
            max_lease_floor: Duration::from_secs_f64(DEFAULT_MAX_LEASE_SECS),
            verify_fraction: 0.0,
        }
    }
}

impl TrustLimits {
    /// The longest a lease of a job whose slowest measured tile took `slowest` may last.
    pub fn max_lease(&self, slowest: Option<Duration>) -> Duration {
        slowest.map_or(self.max_lease_floor, |s| self.max_lease_floor.max(s.saturating_mul(LEASE_TIME_FACTOR)))
    }
}

/// Why a session was not opened.
#[derive(Debug, thiserror::Error)]
pub enum ConnectRefused {
    #[error("credential {id} already has {sessions} sessions open (--max-sessions-per-credential {max})")]
    Sessions { id: String, sessions: u32, max: u32 },
    #[error("credential {id} already has {slots} slots (--max-slots-per-credential {max})")]
    Slots { id: String, slots: u32, max: u32 },
    #[error("worker {key} is blocklisted: a tile it rendered differed from two other workers' renders (--verify-fraction)")]
    Blocklisted { key: String },
}

/// What one credential holds now.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct CredentialUse {
    pub sessions: u32,
    pub slots: u32,
    /// Slow start: the one session of a credential on trial that may hold a lease.
    pub trial_session: Option<u64>,
}

/// A fresh attempt id: 64 bits from the OS random source, never 0 and never one that is live.
pub(super) fn new_attempt(st: &State) -> u64 {
    loop {
        let a = getrandom::u64().expect("the OS random source failed");
        if a != 0 && !st.leases.contains_key(&a) {
            return a;
        }
    }
}

/// One line a second for each kind of refusal.
static REFUSED_LOG: Throttle = Throttle::new(Duration::from_secs(1));

impl Scheduler {
    /// Whether `session` may speak for lease `l`: it holds it, or the lease's stream broke and
    /// this session is the same worker under the same identity (a reconnect).
    pub(super) fn holds(st: &State, session: u64, l: &Lease) -> bool {
        if l.session == session {
            // A session the farm ended (a blocklisted worker's) speaks for nothing any more.
            return st.workers.contains_key(&session);
        }
        l.lost && st.workers.get(&session).is_some_and(|w| w.key == l.key && w.info.worker_id == l.worker_id)
    }

    /// A message about an attempt this session does not hold: counted, logged at most once a
    /// second, and (for a result) answered so an honest worker forgets it.
    pub(super) fn refuse(&self, st: &mut State, session: u64, attempt: u64, what: &'static str, ack: bool) {
        self.metrics.worker_messages_refused.inc();
        let worker = st.workers.get_mut(&session).map(|w| {
            w.results_fenced += 1;
            w.key.clone()
        });
        if let Some(suppressed) = REFUSED_LOG.allow() {
            tracing::warn!(session, attempt, worker = %Short(worker.as_deref().unwrap_or("?")), suppressed, "{what} refused: the attempt is not this session's lease");
        }
        if ack {
            let reason = "not this session's lease".to_string();
            self.send(st, session, msg(coordinator_message::Msg::Ack(Ack { attempt_id: attempt, accepted: false, reason })));
        }
    }

    /// Room for a new session of `cred` with `slots`, or why not.
    pub(super) fn admit(st: &State, cred: &Credential, key: &str, slots: u32) -> Result<(), ConnectRefused> {
        if st.verify.is_blocklisted(key) {
            return Err(ConnectRefused::Blocklisted { key: Short(key).to_string() });
        }
        let used = st.credentials.get(&cred.id).copied().unwrap_or_default();
        let t = st.trust;
        if used.sessions >= t.max_sessions_per_credential {
            return Err(ConnectRefused::Sessions { id: cred.id.clone(), sessions: used.sessions, max: t.max_sessions_per_credential });
        }
        if used.slots.saturating_add(slots) > t.max_slots_per_credential {
            return Err(ConnectRefused::Slots { id: cred.id.clone(), slots: used.slots, max: t.max_slots_per_credential });
        }
        Ok(())
    }

    /// Slow start: whether `session` must take no lease now because its credential has not
    /// delivered a durable tile yet and already has its one lease (on this session or another).
    /// The first session of such a credential to ask becomes the one that may hold it.
    pub(super) fn on_trial(st: &mut State, session: u64) -> bool {
        let Some(w) = st.workers.get(&session) else {
            return false;
        };
        if w.cred.is_own() || w.cred.shared || st.proven.contains(&w.cred.id) {
            return false;
        }
        let busy = w.busy.len();
        let Some(used) = st.credentials.get_mut(&w.cred.id) else {
            return false;
        };
        match used.trial_session {
            Some(s) if s != session => true,
            Some(_) => busy >= 1,
            None => {
                used.trial_session = Some(session);
                busy >= 1
            }
        }
    }

    /// A tile delivered on `session` is durable: its credential is past slow start.
    pub(super) fn prove(st: &mut State, session: u64) {
        if let Some(w) = st.workers.get(&session) {
            if !w.cred.is_own() && st.proven.insert(w.cred.id.clone()) {
                tracing::info!(credential = %w.cred.id, "credential past slow start: its first tile is durable");
            }
        }
    }

    /// Sets the per-credential caps and the lease floor (`hemifarm serve`'s flags).
    pub fn set_trust_limits(&self, t: TrustLimits) {
        self.lock().trust = t;
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

    #[test]
    fn another_session_cannot_deliver_or_fail_a_lease_it_does_not_hold() {
        let f = fixture("bound", Duration::from_secs(60));
        let id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a = assignment(&mut rx1);
        let (w2, mut rx2) = f.worker("w2");
        // w2 knows w1's attempt id: its result and its error are refused, w1's lease stands.
        let mut forged = result_for(&a);
        forged.pixels = vec![0x3f; forged.pixels.len()].into();
        f.farm.sched.on_result(w2, forged);
        assert!(!ack(&mut rx2).accepted);
        f.farm.sched.on_error(w2, a.attempt_id, "forged".into(), None);
        assert_eq!(f.status(&id).attempts.retries, 0);
        f.farm.sched.on_result(w1, result_for(&a));
        assert!(ack(&mut rx1).accepted);
        f.wait_done(&id);
        let stored = f.stored_tiles(&id);
        assert!(stored[0].1.iter().all(|&b| b == 0), "the forged pixels were stored");
    }

    #[test]
    fn attempt_ids_are_random() {
        let f = fixture("ids", Duration::from_secs(60));
        f.job(0, 32); // 16 tiles
        let (_w, mut rx) = f.worker_with_slots("w", 16);
        let ids: Vec<u64> = (0..16).map(|_| assignment(&mut rx).attempt_id).collect();
        // Sequential ids differ by small steps; 64 random bits almost never do.
        let close = ids.windows(2).filter(|p| p[0].abs_diff(p[1]) < 1 << 32).count();
        assert!(close <= 1, "{ids:x?}");
    }

    #[test]
    fn a_new_credential_holds_one_lease_until_a_tile_of_it_is_durable() {
        let f = fixture("slow-start", Duration::from_secs(60));
        let id = f.job(0, 32); // 16 tiles
        let cred = Credential { id: "cred-new".into(), shared: false };
        let mut sessions: Vec<_> = (0..3)
            .map(|n| {
                let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
                let info = WorkerInfo { slots: 4, ..WorkerInfo::in_process(format!("n{n}")) };
                (f.farm.sched.connect_as(info, cred.clone(), tx, &[]).unwrap(), rx)
            })
            .collect();
        std::thread::sleep(Duration::from_millis(20));
        let mut got: Vec<(u64, Assignment)> = Vec::new();
        for (s, rx) in sessions.iter_mut() {
            got.extend(std::iter::from_fn(|| rx.try_recv().ok()).filter_map(|m| match m.msg {
                Some(coordinator_message::Msg::Assignment(a)) => Some((*s, a)),
                _ => None,
            }));
        }
        assert_eq!(got.len(), 1, "12 slots of a new credential took {} tiles", got.len());
        let (s, a) = got.pop().unwrap();
        f.farm.sched.on_result(s, result_for(&a));
        // Durable: every slot of the credential fills.
        let t = Instant::now();
        let mut leased = 0;
        while leased < 12 {
            assert!(t.elapsed() < Duration::from_secs(5), "{leased} of 12 slots filled after the first durable tile");
            for (_, rx) in sessions.iter_mut() {
                leased += std::iter::from_fn(|| rx.try_recv().ok())
                    .filter(|m| matches!(m.msg, Some(coordinator_message::Msg::Assignment(_))))
                    .count();
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        assert_eq!(f.status(&id).tiles.done, 1);
    }

    #[test]
    fn sessions_and_slots_are_capped_per_credential() {
        let f = fixture("caps", Duration::from_secs(60));
        f.farm.sched.set_trust_limits(TrustLimits {
            max_sessions_per_credential: 2,
            max_slots_per_credential: 3,
            max_lease_floor: Duration::from_secs(60),
            ..TrustLimits::default()
        });
        let cred = Credential { id: "cred-x".into(), shared: true };
        let connect = |name: &str, slots: u32| {
            let (tx, _rx) = tokio::sync::mpsc::unbounded_channel();
            let info =
                WorkerInfo { worker_id: name.into(), hostname: "t".into(), version: "t".into(), slots, peer: "t".into(), tags: vec![] };
            f.farm.sched.connect_as(info, cred.clone(), tx, &[])
        };
        let a = connect("a", 1).unwrap();
        assert!(connect("b", 3).is_err(), "4 slots > 3");
        let _b = connect("b", 2).unwrap();
        let e = connect("c", 1).unwrap_err().to_string();
        assert!(e.contains("2 sessions") && e.contains("--max-sessions-per-credential"), "{e}");
        // A session that ends gives its share back.
        f.farm.sched.disconnect(a);
        connect("c", 1).unwrap();
    }
}
