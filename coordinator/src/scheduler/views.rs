//! The API's read-only views of the scheduler: job statuses and the connected workers, as typed
//! structs ([`JobStatus`], [`WorkerStatus`]) that serialise to the JSON the API has always
//! returned and describe themselves to the OpenAPI document. Taken under the lock and copied out,
//! so a slow client never holds the scheduler.

use super::{Scheduler, WorkerRt};
use crate::job::{JobRt, JobState, JobStatus, now_unix};
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use utoipa::ToSchema;

/// One connected worker session: an element of `GET /v1/workers`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkerStatus {
    /// The worker's own id (stable across its reconnects).
    pub id: String,
    /// This session's number (a reconnect opens a new one).
    pub session: u64,
    pub hostname: String,
    pub version: String,
    /// The worker's address as the coordinator sees it.
    pub peer: String,
    /// The credential it authenticated with: its fingerprint (`cred-…`, `cert-…`), `local`,
    /// `shared` or `open` (`crate::credentials`), never the secret. The failure policy, the
    /// caps and the blocklist count this, not `id`.
    pub credential: String,
    pub slots: u32,
    /// Slots rendering a tile now.
    pub busy: u64,
    /// Unix seconds.
    pub connected_at: f64,
    pub tiles_done: u64,
    pub tiles_failed: u64,
    pub results_fenced: u64,
    pub leases_expired: u64,
    /// Being drained (`POST /v1/workers/{id}/drain`): it finishes its leases and gets no new
    /// ones; once `busy` is 0 it may be stopped.
    pub draining: bool,
    /// What the node offers (`hemifarm-worker --tag`), matched by a job's `requires`.
    pub tags: Vec<String>,
}

impl Scheduler {
    pub fn job_status(&self, id: &str) -> Option<JobStatus> {
        let st = self.lock();
        st.jobs.get(id).map(|j| j.status(now_unix()))
    }
    pub fn job_state(&self, id: &str) -> Option<JobState> {
        self.lock().jobs.get(id).map(|j| j.state)
    }
    /// Who submitted job `id` (`None` inside: no owner), without building its status.
    pub fn job_owner(&self, id: &str) -> Option<Option<String>> {
        self.lock().jobs.get(id).map(|j| j.owner.clone())
    }
    /// Every job, newest first.
    pub fn list_jobs(&self) -> Vec<JobStatus> {
        let st = self.lock();
        let now = now_unix();
        let mut v: Vec<&JobRt> = st.jobs.values().collect();
        v.sort_by_key(|j| Reverse(j.seq));
        v.into_iter().map(|j| j.status(now)).collect()
    }
    /// Every open worker session, oldest first.
    pub fn workers(&self) -> Vec<WorkerStatus> {
        let st = self.lock();
        let mut v: Vec<(&u64, &WorkerRt)> = st.workers.iter().collect();
        v.sort_by_key(|(s, _)| **s);
        v.into_iter()
            .map(|(&session, w)| WorkerStatus {
                id: w.info.worker_id.clone(),
                session,
                hostname: w.info.hostname.clone(),
                version: w.info.version.clone(),
                peer: w.info.peer.clone(),
                credential: w.cred.id.clone(),
                slots: w.info.slots,
                busy: w.busy.len() as u64,
                connected_at: w.connected_at,
                tiles_done: w.tiles_done,
                tiles_failed: w.tiles_failed,
                results_fenced: w.results_fenced,
                leases_expired: w.leases_expired,
                draining: st.drained.contains(&w.info.worker_id),
                tags: w.info.tags.clone(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

    fn keys(v: &serde_json::Value) -> Vec<String> {
        let mut k: Vec<String> = v.as_object().expect("an object").keys().cloned().collect();
        k.sort();
        k
    }

    /// The typed views serialise to exactly the field names the API has always returned
    /// (clients and the dashboard read them by name), with `null` for unknowns.
    #[test]
    fn the_views_keep_the_api_field_names() {
        let f = fixture("views", Duration::from_secs(60));
        let id = f.job(3, 8);
        let (_w, _rx) = f.worker("w1");
        let s = serde_json::to_value(f.status(&id)).unwrap();
        let want = [
            "after",
            "attempts",
            "cache_hit_ratio",
            "created_at",
            "elapsed",
            "error",
            "estimated_relmse",
            "eta",
            "finished_at",
            "frames",
            "height",
            "id",
            "max_workers",
            "method",
            "owner",
            "passes_done",
            "priority",
            "progress",
            "rays",
            "requires",
            "scene",
            "settings",
            "spp",
            "started_at",
            "state",
            "tile_size",
            "tiles",
            "unservable",
            "waiting_for",
            "webhooks",
            "width",
        ];
        assert_eq!(keys(&s), want);
        assert_eq!(keys(&s["tiles"]), ["done", "failed", "queued", "resumed", "running", "total"]);
        assert_eq!(keys(&s["scene"]), ["hash", "triangles", "warnings"]);
        assert_eq!(keys(&s["attempts"]), ["leases_expired", "leases_lost", "results_fenced", "retries"]);
        assert_eq!(keys(&s["frames"]), ["done", "list", "total"]);
        assert_eq!(keys(&s["frames"]["list"][0]), ["frame", "passes_done", "state", "tiles_done", "tiles_total"]);
        assert_eq!((s["state"].as_str(), s["method"].as_str(), s["priority"].as_i64()), (Some("running"), Some("path"), Some(3)));
        assert!(s["error"].is_null() && s["finished_at"].is_null(), "{s}");
        let w = serde_json::to_value(&f.farm.sched.workers()[0]).unwrap();
        let want = [
            "busy",
            "connected_at",
            "credential",
            "draining",
            "hostname",
            "id",
            "leases_expired",
            "peer",
            "results_fenced",
            "session",
            "slots",
            "tags",
            "tiles_done",
            "tiles_failed",
            "version",
        ];
        assert_eq!(keys(&w), want);
        assert_eq!((w["id"].as_str(), w["busy"].as_u64()), (Some("w1"), Some(1)));
        assert_eq!(w["credential"], "in-process-w1");
    }
}
