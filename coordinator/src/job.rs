//! A job's data, in the three shapes it takes: as stored ([`JobRecord`], [`TileRecord`]), as
//! the scheduler holds it ([`JobRt`]: its tiles' states, counters and statistics) and as the
//! API reports it ([`JobStatus`], the body of `GET /v1/jobs/{id}`). The store and the scheduler
//! both import this module and it imports neither, so neither depends on the other through it.

use hemifarm_render::Rect;
use hemifarm_render::settings::{Method, RenderSettings};
use hemifarm_render::stats::RenderStats;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::Instant;
use utoipa::ToSchema;

/// A job's state; the JSON and the store's `jobs.state` column hold it lowercase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    Queued,
    Running,
    Done,
    Failed,
    Canceled,
}

impl JobState {
    pub fn name(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Canceled => "canceled",
        }
    }

    pub fn parse(s: &str) -> Option<JobState> {
        Some(match s {
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "done" => JobState::Done,
            "failed" => JobState::Failed,
            "canceled" => JobState::Canceled,
            _ => return None,
        })
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Done | JobState::Failed | JobState::Canceled)
    }

    /// Every state, in the order `/metrics` lists them.
    pub const ALL: [JobState; 5] = [JobState::Queued, JobState::Running, JobState::Done, JobState::Failed, JobState::Canceled];
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A stored state that is none of [`JobState`]'s names.
#[derive(Debug, thiserror::Error)]
#[error("unknown job state {0:?}")]
pub struct UnknownState(pub String);

impl std::str::FromStr for JobState {
    type Err = UnknownState;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        JobState::parse(s).ok_or_else(|| UnknownState(s.to_string()))
    }
}

/// A tile's state in the scheduler (not part of the API: the status counts tiles instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TileState {
    Queued,
    Leased,
    /// Result accepted, waiting for the store to make it durable.
    Persisting,
    Done,
}

/// A job as stored (one row of `jobs`).
#[derive(Clone, Debug)]
pub struct JobRecord {
    pub id: String,
    pub seq: i64,
    pub state: JobState,
    pub priority: i64,
    pub scene_hash: String,
    pub settings_json: String,
    pub tile_size: u32,
    pub width: u32,
    pub height: u32,
    pub created_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub error: Option<String>,
    pub triangles: u64,
    pub warnings_json: String,
}

/// A finished tile as stored: where its pixels are and what it took.
#[derive(Clone, Debug)]
pub struct TileRecord {
    pub idx: u32,
    pub offset: u64,
    pub len: u32,
    /// CRC-32 of the bytes (None for rows stored before checksums existed).
    pub crc: Option<u32>,
    pub stats: RenderStats,
}

/// A stored job that cannot be loaded.
#[derive(Debug, thiserror::Error)]
#[error("job {id}: stored settings: {source}")]
pub struct BadRecord {
    pub id: String,
    pub source: serde_json::Error,
}

#[derive(Clone, Debug)]
pub struct TileRt {
    pub state: TileState,
    /// The latest attempt: the only one whose result is accepted (fencing).
    pub attempt: u64,
    /// Where the finished tile's pixels are in `tiles.bin`.
    pub offset: u64,
    pub len: u32,
    /// CRC-32 of those bytes, checked before stitching (None: unverifiable, re-rendered).
    pub crc: Option<u32>,
    pub failures: u32,
    /// Distinct workers that failed this tile (3 fail the job).
    pub failed_on: Vec<String>,
    pub last_error: Option<String>,
}

impl TileRt {
    pub fn new() -> Self {
        TileRt { state: TileState::Queued, attempt: 0, offset: 0, len: 0, crc: None, failures: 0, failed_on: Vec::new(), last_error: None }
    }
}

#[derive(Debug)]
pub struct JobRt {
    pub id: String,
    pub seq: i64,
    pub priority: i64,
    pub state: JobState,
    pub scene_hash: String,
    pub settings: RenderSettings,
    /// Sent verbatim in every assignment.
    pub settings_json: Arc<str>,
    pub width: u32,
    pub height: u32,
    pub tile_size: u32,
    pub rects: Arc<Vec<Rect>>,
    pub tiles: Vec<TileRt>,
    /// Tiles waiting for a worker (may hold stale entries; popping skips non-queued tiles).
    pub queue: VecDeque<u32>,
    pub done: usize,
    pub running: usize,
    pub stats: RenderStats,
    pub created_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub error: Option<String>,
    pub triangles: u64,
    pub warnings: Vec<String>,
    /// Tiles found finished when this coordinator started (not rendered again).
    pub resumed: usize,
    pub leases_expired: u64,
    pub leases_lost: u64,
    pub results_fenced: u64,
    pub retries: u64,
    /// Tiles that failed at least once (kept as a count: status must not scan every tile).
    pub failed_tiles: usize,
    /// Failures per worker id, and workers kept off this job until an instant.
    pub worker_failures: HashMap<String, u32>,
    pub barred: HashMap<String, Instant>,
    pub stitching: bool,
}

impl JobRt {
    /// A job from its stored record; `done` lists the tiles already durable.
    pub fn from_record(rec: &JobRecord, done: &[TileRecord]) -> Result<JobRt, BadRecord> {
        let settings: RenderSettings =
            serde_json::from_str(&rec.settings_json).map_err(|source| BadRecord { id: rec.id.clone(), source })?;
        let state = rec.state;
        let rects = hemifarm_render::plan_tiles(rec.width, rec.height, rec.tile_size);
        let mut tiles = vec![TileRt::new(); rects.len()];
        let mut stats = RenderStats::default();
        let mut n_done = 0;
        for t in done {
            if let Some(tile) = tiles.get_mut(t.idx as usize) {
                if tile.state != TileState::Done {
                    tile.state = TileState::Done;
                    tile.offset = t.offset;
                    tile.len = t.len;
                    tile.crc = t.crc;
                    stats.add(&t.stats);
                    n_done += 1;
                }
            }
        }
        let queue = if state.is_terminal() {
            VecDeque::new()
        } else {
            (0..tiles.len() as u32).filter(|&i| tiles[i as usize].state == TileState::Queued).collect()
        };
        Ok(JobRt {
            id: rec.id.clone(),
            seq: rec.seq,
            priority: rec.priority,
            state,
            scene_hash: rec.scene_hash.clone(),
            settings,
            settings_json: Arc::from(rec.settings_json.as_str()),
            width: rec.width,
            height: rec.height,
            tile_size: rec.tile_size,
            rects: Arc::new(rects),
            tiles,
            queue,
            done: n_done,
            running: 0,
            stats,
            created_at: rec.created_at,
            started_at: rec.started_at,
            finished_at: rec.finished_at,
            error: rec.error.clone(),
            triangles: rec.triangles,
            warnings: serde_json::from_str(&rec.warnings_json).unwrap_or_default(),
            resumed: n_done,
            leases_expired: 0,
            leases_lost: 0,
            results_fenced: 0,
            retries: 0,
            failed_tiles: 0,
            worker_failures: HashMap::new(),
            barred: HashMap::new(),
            stitching: false,
        })
    }

    pub fn total(&self) -> usize {
        self.tiles.len()
    }

    pub fn progress(&self) -> f64 {
        if self.total() == 0 { 1.0 } else { self.done as f64 / self.total() as f64 }
    }

    /// The status document of `GET /v1/jobs/{id}` (and of each SSE event).
    pub fn status(&self, now: f64) -> JobStatus {
        let elapsed = self.started_at.map(|s| (self.finished_at.unwrap_or(now) - s).max(0.0));
        let p = self.progress();
        let eta = match (self.state, elapsed) {
            (JobState::Done, _) => Some(0.0),
            (JobState::Running, Some(e)) if p > 0.0 && self.done > self.resumed => {
                // Rate over the tiles this coordinator rendered, so resumed ones don't flatter it.
                let fresh = (self.done - self.resumed) as f64 / self.total() as f64;
                Some(e * (1.0 - p) / fresh)
            }
            _ => None,
        };
        JobStatus {
            id: self.id.clone(),
            state: self.state,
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
        }
    }
}

/// A job's status: `GET /v1/jobs/{id}`, each element of `GET /v1/jobs`, each SSE event.
/// Options serialise as `null` (not omitted): clients read a missing `eta` as "unknown".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobStatus {
    pub id: String,
    pub state: JobState,
    /// Higher first; FIFO within a priority.
    pub priority: i64,
    /// Fraction of tiles done, 0..=1.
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
}

/// A job's tiles by state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TileCounts {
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

/// Seconds since the Unix epoch.
pub fn now_unix() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}
