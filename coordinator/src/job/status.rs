//! A job as the API reports it: [`JobStatus`] (the body of `GET /v1/jobs/{id}`, each element
//! of `GET /v1/jobs`, each SSE event) and its parts, computed from the scheduler's [`JobRt`].

use super::{JobRt, JobState};
use hemifarm_render::passes::PassRule;
use hemifarm_render::settings::{Method, RenderSettings};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A job's status: `GET /v1/jobs/{id}`, each element of `GET /v1/jobs`, each SSE event.
/// Options serialise as `null` (not omitted): clients read a missing `eta` as "unknown".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobStatus {
    pub id: String,
    pub state: JobState,
    /// The API token name that submitted the job: it alone (or an admin) may cancel, pause,
    /// re-prioritise or delete it. `null` on an open farm (and for jobs from before owners).
    #[schema(required = true)]
    pub owner: Option<String>,
    /// Higher first; within a priority owners share the farm by weight (`serve --share`).
    pub priority: i64,
    /// Fraction done, 0..=1: of the tiles, or for a `target_error`/`time_limit` job, whose
    /// passes are decided as they go, of each frame's closest stopping condition (at most
    /// 0.99 per frame until it stops; see `JobRt::progress`).
    #[schema(minimum = 0, maximum = 1)]
    pub progress: f64,
    pub tiles: TileCounts,
    /// Rays traced in the finished tiles.
    pub rays: u64,
    #[schema(minimum = 0, maximum = 1)]
    pub cache_hit_ratio: f64,
    /// Seconds since the first tile was leased (to the end, once finished).
    #[schema(required = true)]
    pub elapsed: Option<f64>,
    /// Seconds left at the current rate; `null` until it can be estimated.
    #[schema(required = true)]
    pub eta: Option<f64>,
    #[schema(required = true)]
    pub error: Option<String>,
    /// Unix seconds.
    pub created_at: f64,
    #[schema(required = true)]
    pub started_at: Option<f64>,
    #[schema(required = true)]
    pub finished_at: Option<f64>,
    pub width: u32,
    pub height: u32,
    pub tile_size: u32,
    pub method: Method,
    pub spp: u32,
    pub settings: RenderSettings,
    pub scene: SceneInfo,
    pub attempts: AttemptCounts,
    /// The job's frames (one, the rest pose or `frame`, unless `frames` lists more).
    pub frames: FrameCounts,
    /// Passes finished on every frame (leading passes whose tiles are all durable).
    pub passes_done: u32,
    /// The worst estimated relMSE of the mean over the frames that have one: each frame's
    /// after its last finished pass (from its second pass of a `target_error`/`time_limit`
    /// job, once written for `passes` N); `null` when unknown (single-pass frames, or none yet).
    #[schema(required = true)]
    pub estimated_relmse: Option<f64>,
    /// Its webhook deliveries (`notify_url`, `serve --webhook`); `null` when it has no webhook.
    #[serde(default)]
    #[schema(required = true)]
    pub webhooks: Option<super::WebhookStatus>,
    /// The jobs this one runs after (`settings.after`), and those of them not done yet (while
    /// any is left the job is `waiting`).
    pub after: Vec<String>,
    pub waiting_for: Vec<String>,
    /// At most this many worker sessions hold its tiles at once (`settings.max_workers`);
    /// `null`: no limit.
    #[schema(required = true)]
    pub max_workers: Option<u32>,
    /// Worker tags a worker needs, every one, to render it (`settings.requires`).
    pub requires: Vec<String>,
    /// Why no connected worker can render it (none holds every tag of `requires`); `null`
    /// when one can.
    #[schema(required = true)]
    pub unservable: Option<String>,
}

/// A job's frames: how many, how many finished, and each one's progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FrameCounts {
    pub total: u64,
    /// Frames stitched into their own file.
    pub done: u64,
    pub list: Vec<FrameStatus>,
}

/// One frame's progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FrameStatus {
    /// The frame number; `null` for the rest pose (a job with neither `frame` nor `frames`).
    #[schema(required = true)]
    pub frame: Option<u32>,
    pub state: FrameState,
    /// Work items (tiles of every pass) durable, and planned (for a `target_error`/`time_limit`
    /// job, the passes decided so far: the total grows with each wave).
    pub tiles_done: u64,
    pub tiles_total: u64,
    pub passes_done: u32,
}

/// Where a frame is: no tile yet, some tiles, all tiles durable and being written, written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FrameState {
    Queued,
    Running,
    Stitching,
    Done,
}

/// A job's tiles (work items: tiles of every pass) by state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TileCounts {
    /// Work items planned: every pass of every frame, or for a `target_error`/`time_limit`
    /// job the passes decided so far (it grows by one wave as each frame's pass finishes).
    pub total: u64,
    pub done: u64,
    pub running: u64,
    pub queued: u64,
    /// Tiles that failed at least once.
    pub failed: u64,
    /// Tiles found finished when this coordinator started (not rendered again).
    pub resumed: u64,
}

/// The job's scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    /// sha256 of the submitted file.
    pub hash: String,
    pub triangles: u64,
    pub warnings: Vec<String>,
}

/// What went wrong along the way (none of it fails the job by itself).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AttemptCounts {
    /// Tiles requeued after a worker reported an error.
    pub retries: u64,
    pub leases_expired: u64,
    pub leases_lost: u64,
    pub results_fenced: u64,
}

impl JobRt {
    /// The per-frame part of the status.
    fn frame_counts(&self) -> FrameCounts {
        let list: Vec<FrameStatus> = (0..self.frames.len())
            .map(|s| {
                let f = &self.frames[s];
                let total = self.plan.frame_len(s) as u64;
                let state = if f.stitched {
                    FrameState::Done
                } else if self.frame_complete(s) {
                    FrameState::Stitching
                } else if f.done > 0 {
                    FrameState::Running
                } else {
                    FrameState::Queued
                };
                FrameStatus {
                    frame: self.plan.frames[s],
                    state,
                    tiles_done: f.done as u64,
                    tiles_total: total,
                    passes_done: self.passes_done(s),
                }
            })
            .collect();
        FrameCounts { total: list.len() as u64, done: self.frames.iter().filter(|f| f.stitched).count() as u64, list }
    }

    /// Fraction of the job done, 0..=1. For a fixed plan, the fraction of its items durable.
    /// An open plan's total is unknown until its last frame closes, so each open frame counts
    /// by the closest of its stopping conditions, assuming the estimated relMSE falls as 1 /
    /// passes: passes / `passes`, target / estimate (`target_error`), elapsed / `time_limit`;
    /// at most 0.99 until the frame closes.
    pub fn progress(&self, now: f64) -> f64 {
        if self.total() == 0 || self.state == JobState::Done {
            return 1.0;
        }
        if !self.plan.open.iter().any(|&o| o) {
            return self.done as f64 / self.total() as f64;
        }
        let rule = PassRule::new(&self.settings);
        let elapsed = self.started_at.map_or(0.0, |s| (now - s).max(0.0));
        let frame = |s: usize| -> f64 {
            let f = &self.frames[s];
            if !self.plan.open[s] {
                return f.done as f64 / self.plan.frame_len(s).max(1) as f64;
            }
            // Passes done, with the share of the wave under way.
            let planned = self.plan.passes(s);
            let last = self.plan.pass_ranges[s].last().map_or(1, |r| r.len().max(1));
            let passes = (planned - 1) as f64 + f.pass_done.last().map_or(0, |&d| d) as f64 / last as f64;
            let mut p = passes / rule.max_passes as f64;
            if let (Some(target), Some(est)) = (rule.target_error, f.estimated_relmse) {
                // The estimate is of the passes before the wave under way.
                p = p.max(passes / (planned - 1).max(1) as f64 * target / est);
            }
            if let Some(t) = rule.time_limit {
                p = p.max(elapsed / t);
            }
            p.min(0.99)
        };
        (0..self.frames.len()).map(frame).sum::<f64>() / self.frames.len() as f64
    }

    /// The status document of `GET /v1/jobs/{id}` (and of each SSE event).
    pub fn status(&self, now: f64) -> JobStatus {
        let elapsed = self.started_at.map(|s| (self.finished_at.unwrap_or(now) - s).max(0.0));
        let p = self.progress(now);
        let open = self.plan.open.iter().any(|&o| o);
        let eta = match (self.state, elapsed) {
            (JobState::Done, _) => Some(0.0),
            // An open plan: at the rate of its progress so far (resumed tiles not told apart).
            (JobState::Running, Some(e)) if open && p > 0.0 => Some(e * (1.0 - p) / p),
            (JobState::Running, Some(e)) if p > 0.0 && self.done > self.resumed => {
                // Rate over the tiles this coordinator rendered, so resumed ones don't flatter it.
                let fresh = (self.done - self.resumed) as f64 / self.total() as f64;
                Some(e * (1.0 - p) / fresh)
            }
            _ => None,
        };
        let frames = self.frame_counts();
        let passes_done = frames.list.iter().map(|f| f.passes_done).min().unwrap_or(0);
        let relmse: Vec<f64> = self.frames.iter().filter_map(|f| f.estimated_relmse).collect();
        let estimated_relmse = if relmse.is_empty() { None } else { Some(relmse.iter().cloned().fold(0.0, f64::max)) };
        JobStatus {
            id: self.id.clone(),
            state: self.state,
            owner: self.owner.clone(),
            priority: self.priority,
            progress: p,
            tiles: TileCounts {
                total: self.total() as u64,
                done: self.done as u64,
                running: self.running as u64,
                queued: self.total().saturating_sub(self.done + self.running) as u64,
                failed: self.failed_tiles as u64,
                resumed: self.resumed as u64,
            },
            rays: self.stats.rays.total(),
            cache_hit_ratio: self.stats.cache_hit_ratio(),
            elapsed,
            eta,
            error: self.error.clone(),
            created_at: self.created_at,
            started_at: self.started_at,
            finished_at: self.finished_at,
            width: self.width,
            height: self.height,
            tile_size: self.tile_size,
            method: self.settings.method,
            spp: self.settings.spp(),
            settings: self.settings.clone(),
            scene: SceneInfo { hash: self.scene_hash.clone(), triangles: self.triangles, warnings: self.warnings.clone() },
            attempts: AttemptCounts {
                retries: self.retries,
                leases_expired: self.leases_expired,
                leases_lost: self.leases_lost,
                results_fenced: self.results_fenced,
            },
            frames,
            passes_done,
            estimated_relmse,
            webhooks: None,
            after: self.constraints.after.clone(),
            waiting_for: self.waiting_for.clone(),
            max_workers: self.constraints.max_workers,
            requires: self.constraints.requires.clone(),
            unservable: self.unservable.clone(),
        }
    }
}
