//! Which job a free slot goes to: of the jobs the session may serve ([`servable`]: not paused,
//! not barred, every tag the job requires, under its `max_workers`), the one of the highest
//! priority that is furthest below its fair share. Priorities stay strict (a higher one is
//! always served first); within one, owners (the API token that submitted the job,
//! [`crate::job::JobRt::owner`]) share the farm's slots by weight, and an owner's jobs share
//! its part equally.
//!
//! The rule is max–min fairness over held tiles, the greedy form of weighted fair queueing
//! (Demers, Keshav and Shenker, "Analysis and simulation of a fair queueing algorithm", 1989):
//! a freed slot goes to the owner holding the fewest tiles (live leases) per unit of weight,
//! then, of its jobs, to the one holding the fewest (and of those, the one with the fewest
//! tiles left to lease); other ties go to the job first in service order (submitted first), so
//! one owner's one job at a time is served as before. Counting held
//! tiles, not tiles finished, shares slot-time: an owner of slow tiles holds as many slots as
//! an owner of fast ones. A one-tile job is never starved behind a job of 10,000 tiles: it
//! holds none, so it is its owner's choice for that owner's next slot.
//!
//! Weights come from `serve --share OWNER=WEIGHT` (repeatable); an owner not listed, and the
//! jobs of an open farm (no owner), weigh [`DEFAULT_WEIGHT`].

use super::{ReadyKey, State};
use crate::job::{JobRt, JobState};
use std::collections::HashMap;
use std::time::Instant;

/// The weight of an owner `serve --share` does not name.
pub const DEFAULT_WEIGHT: u32 = 1;

/// The largest weight `serve --share` takes (so weight × running tiles cannot overflow).
pub const MAX_WEIGHT: u32 = 1_000_000;

/// Owners' weights (`serve --share`).
#[derive(Clone, Debug, Default)]
pub struct Shares(HashMap<String, u32>);

impl Shares {
    /// Parses `OWNER=WEIGHT` flags; the error names the bad one.
    pub fn parse(flags: &[String]) -> Result<Shares, String> {
        let mut m = HashMap::new();
        for f in flags {
            let (owner, w) = f.split_once('=').ok_or_else(|| format!("--share {f:?} must be OWNER=WEIGHT"))?;
            let w: u32 = w.trim().parse().map_err(|_| format!("--share {f:?}: the weight must be an integer in 1..={MAX_WEIGHT}"))?;
            if owner.is_empty() || !(1..=MAX_WEIGHT).contains(&w) {
                return Err(format!("--share {f:?}: an owner name and a weight in 1..={MAX_WEIGHT} are needed"));
            }
            if m.insert(owner.to_string(), w).is_some() {
                return Err(format!("--share names owner {owner:?} twice"));
            }
        }
        Ok(Shares(m))
    }

    /// `owner`'s weight.
    pub fn weight(&self, owner: Option<&str>) -> u32 {
        owner.and_then(|o| self.0.get(o).copied()).unwrap_or(DEFAULT_WEIGHT)
    }
}

/// Whether a job's next tile may go to session `session`, whose failure key is `w_key`, now:
/// the job is neither paused nor waiting, the worker not barred from it, it holds every tag the job requires,
/// it already holds one of the job's tiles or the job is under its `max_workers`, and some
/// queued tile is not one its credential already rendered for verification ([`super::verify`]).
pub(super) fn servable(st: &State, job: &JobRt, session: u64, w_key: &str, now: Instant) -> bool {
    // A paused job takes no new tiles; a waiting one none until its `after` jobs are done
    // (`pick` looks past the dispatch loop's first choice, so it must check both too).
    !matches!(job.state, JobState::Paused | JobState::Waiting)
        && !job.barred.get(w_key).is_some_and(|&t| now < t)
        // Every queued tile is one this credential has already rendered for verification.
        && !st.verify.only_excluded(job, w_key)
        && st.workers.get(&session).is_some_and(|w| super::tags::serves(w, job))
        && within_max_workers(st, job, session)
}

/// `max_workers`: the distinct sessions holding live leases of the job, this one among them or
/// fewer than the limit. Counted from the leases (as many as the farm's busy slots) only for a
/// job that has a limit.
fn within_max_workers(st: &State, job: &JobRt, session: u64) -> bool {
    let Some(max) = job.constraints.max_workers else { return true };
    let mut holders: Vec<u64> = Vec::new();
    for l in st.leases.values().filter(|l| l.is_live() && l.job_id == job.id) {
        if l.session == session {
            return true;
        }
        if !holders.contains(&l.session) {
            holders.push(l.session);
            if holders.len() >= max as usize {
                return false;
            }
        }
    }
    true
}

/// Tiles held by workers (live leases) by owner and by job, counted once per dispatch round,
/// only when a choice has to be made, and kept up to date by [`Usage::leased`]. Leases, not
/// [`JobRt::running`]: a tile whose result is being stored no longer holds a slot.
#[derive(Default)]
pub(super) struct Usage(Option<Counts>);

#[derive(Default)]
struct Counts {
    owners: HashMap<Option<String>, u64>,
    jobs: HashMap<String, u64>,
}

impl Usage {
    fn counts(&mut self, st: &State) -> &Counts {
        self.0.get_or_insert_with(|| {
            let mut c = Counts::default();
            for l in st.leases.values().filter(|l| l.is_live()) {
                if let Some(j) = st.jobs.get(&l.job_id) {
                    *c.owners.entry(j.owner.clone()).or_default() += 1;
                    *c.jobs.entry(j.id.clone()).or_default() += 1;
                }
            }
            c
        })
    }

    /// Counts a tile of `job` just leased.
    pub(super) fn leased(&mut self, job: &JobRt) {
        if let Some(c) = self.0.as_mut() {
            *c.owners.entry(job.owner.clone()).or_default() += 1;
            *c.jobs.entry(job.id.clone()).or_default() += 1;
        }
    }
}

/// Of the servable jobs at `first`'s priority (`first` is the first one in service order), the
/// one whose owner and then whose job is furthest below its share.
pub(super) fn pick(st: &State, usage: &mut Usage, first: ReadyKey, session: u64, w_key: &str, now: Instant) -> ReadyKey {
    let prio = first.0;
    let mut group = st.ready.range(first.clone()..).take_while(|k| k.0 == prio);
    group.next();
    if group.next().is_none() {
        // The only job of its priority: nothing to share.
        return first;
    }
    let c = usage.counts(st);
    // The best job so far, its owner's held tiles and weight, and its own held tiles.
    let mut best: Option<(&JobRt, u64, u64, u64)> = None;
    for key in st.ready.range(first.clone()..).take_while(|k| k.0 == prio) {
        let job = &st.jobs[&key.2];
        if !servable(st, job, session, w_key, now) {
            continue;
        }
        let u = c.owners.get(&job.owner).copied().unwrap_or(0);
        let w = st.shares.weight(job.owner.as_deref()) as u64;
        let n = c.jobs.get(&job.id).copied().unwrap_or(0);
        let better = match best {
            None => true,
            // The same owner: its job holding fewer tiles, then the one with fewer left to
            // lease (so a one-tile job beats a big one holding none too). Another owner: u / w < bu / bw,
            // cross-multiplied (weights ≤ MAX_WEIGHT: no overflow). Ties keep the job first
            // in service order.
            Some((bj, _, _, bn)) if bj.owner == job.owner => (n, job.queue.len()) < (bn, bj.queue.len()),
            Some((_, bu, bw, _)) => u * bw < bu * w,
        };
        if better {
            best = Some((job, u, w, n));
        }
    }
    best.map(|b| super::ready_key(b.0)).unwrap_or(first)
}

#[cfg(test)]
mod tests {
    use super::Shares;

    #[test]
    fn share_flags_parse_or_name_the_bad_one() {
        let s = Shares::parse(&["alice=3".into(), "bob=1".into()]).unwrap();
        assert_eq!((s.weight(Some("alice")), s.weight(Some("bob")), s.weight(Some("carol")), s.weight(None)), (3, 1, 1, 1));
        for bad in ["alice", "alice=0", "=2", "alice=x", "alice=1000001"] {
            let e = Shares::parse(&[bad.into()]).unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert!(Shares::parse(&["a=1".into(), "a=2".into()]).unwrap_err().contains("twice"));
    }
}
