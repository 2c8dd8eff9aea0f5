//! Retention: finished jobs deleted with their files (tiles, frames, previews; the scene file
//! stays, it is shared by content hash), by an admin's `DELETE /v1/jobs?state=done&before=T`
//! or by `serve --keep-days N`, which deletes every job finished more than N days ago once an
//! hour (and at start). A job is deleted as `DELETE /v1/jobs/{id}` deletes it: committed before
//! it is reported, never half gone.

use crate::farm::Farm;
use crate::job::{JobState, now_unix};
use crate::store::StoreError;
use std::sync::Arc;
use std::time::Duration;

/// How often `--keep-days` looks for jobs to delete.
pub const SWEEP_PERIOD: Duration = Duration::from_secs(3600);

/// Deletes the finished jobs in `states` whose `finished_at` is before `before` (Unix seconds);
/// their ids, oldest first. Stops at the first job the store cannot delete (that one stays).
pub async fn delete_finished(farm: &Farm, states: &[JobState], before: f64) -> Result<Vec<String>, StoreError> {
    let ids = farm.sched.finished_before(states, before);
    let mut deleted = Vec::with_capacity(ids.len());
    for id in ids {
        if farm.sched.delete(&id).await? {
            deleted.push(id);
        }
    }
    Ok(deleted)
}

/// `serve --keep-days`: forever, every [`SWEEP_PERIOD`], deletes the jobs finished (done,
/// failed or canceled) more than `days` days ago.
pub async fn keep_days(farm: Arc<Farm>, days: f64) {
    let finished = [JobState::Done, JobState::Failed, JobState::Canceled];
    loop {
        match delete_finished(&farm, &finished, now_unix() - days * 86_400.0).await {
            Ok(ids) if !ids.is_empty() => tracing::info!(jobs = ids.len(), days, "retention: deleted finished jobs"),
            Ok(_) => {}
            Err(e) => tracing::error!("retention: cannot delete finished jobs: {e}"),
        }
        tokio::time::sleep(SWEEP_PERIOD).await;
    }
}
