//! Worker tags and a job's `requires`: a job that requires tags is leased only to sessions whose
//! hello declared every one of them (`hemifarm-worker --tag`, checked by
//! [`hemifarm_worker::tags::check`]). A job that no connected worker can serve says so in its
//! status ([`JobRt::unservable`]), kept current as workers come and go and jobs arrive.

use super::{State, WorkerRt};
use crate::job::JobRt;

/// Whether session `w` holds every tag job `job` requires.
pub(super) fn serves(w: &WorkerRt, job: &JobRt) -> bool {
    job.constraints.requires.iter().all(|t| w.info.tags.contains(t))
}

/// Sets [`JobRt::unservable`] on every unfinished job that requires tags.
pub(super) fn refresh_unservable(st: &mut State) {
    let State { jobs, workers, .. } = st;
    for job in jobs.values_mut().filter(|j| !j.constraints.requires.is_empty()) {
        job.unservable = if job.state.is_terminal() || workers.values().any(|w| serves(w, job)) {
            None
        } else {
            let tags = job.constraints.requires.join(", ");
            Some(format!("no connected worker has every tag it requires ({tags}); start one with hemifarm-worker --tag for each"))
        };
    }
}
