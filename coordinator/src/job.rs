//! A job's data, in the three shapes it takes: as stored ([`JobRecord`], [`TileRecord`]), as
//! the scheduler holds it ([`JobRt`]: its tiles' states, counters and statistics) and as the
//! API reports it ([`JobStatus`], the body of `GET /v1/jobs/{id}`). The store and the scheduler
//! both import this module and it imports neither, so neither depends on the other through it.

use hemifarm_render::passes::{PassAccumulator, PassRule};
use hemifarm_render::settings::{Method, RenderSettings};
use hemifarm_render::stats::RenderStats;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::Instant;
use utoipa::ToSchema;

mod plan;
pub use plan::{Plan, WaveMismatch, WorkItem};

/// A job's state; the JSON and the store's `jobs.state` column hold it lowercase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    Queued,
    Running,
    /// Paused by its owner or an admin: leased tiles finish, no new ones are leased until it
    /// is resumed (`POST /v1/jobs/{id}/resume`).
    Paused,
    Done,
    Failed,
    Canceled,
}

impl JobState {
    pub fn name(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Paused => "paused",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Canceled => "canceled",
        }
    }

    pub fn parse(s: &str) -> Option<JobState> {
        Some(match s {
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "paused" => JobState::Paused,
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
    pub const ALL: [JobState; 6] =
        [JobState::Queued, JobState::Running, JobState::Paused, JobState::Done, JobState::Failed, JobState::Canceled];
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
    /// The API token name that submitted the job (None: an open farm, or from before owners).
    pub owner: Option<String>,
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

/// A wave as stored (one row of `waves`): the tiles of pass `pass` of frame slot `slot`
/// appended to an open plan at work index `start` (see [`Plan::append_wave`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WaveRecord {
    pub slot: u32,
    pub pass: u32,
    pub start: u32,
    /// Positions in the pass's grid (`plan_pass_tiles`), ascending; `None` for every tile.
    pub tiles: Option<Vec<u32>>,
}

/// A stored job that cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum BadRecord {
    #[error("job {id}: stored settings: {source}")]
    Settings { id: String, source: serde_json::Error },
    #[error("job {id}: stored waves: {source}")]
    Waves { id: String, source: WaveMismatch },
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
    /// Every (frame, pass, tile) of the job, by work index.
    pub plan: Arc<Plan>,
    pub tiles: Vec<TileRt>,
    /// Per frame slot of the plan: progress and stitching.
    pub frames: Vec<FrameRt>,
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
    /// Who submitted it (see [`JobRecord::owner`]).
    pub owner: Option<String>,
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
    /// Where each worker id works in this job (locality, see `scheduler::locality`).
    pub affinity: HashMap<String, Hold>,
    /// A stitcher thread is writing frames of this job (one at a time per job).
    pub stitching: bool,
    /// A wave thread is deciding the next passes of this job's frames (one at a time per job).
    pub waving: bool,
}

/// A worker's place in a job: the frame slot and tile region (pass, tile position in that
/// pass's grid) of the last item it was handed, and whether its session is still open. A
/// closed session's place is kept, so a worker that reconnects carries on where it was, but no
/// longer keeps other workers off it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hold {
    pub slot: u32,
    pub pass: u32,
    pub pos: u32,
    pub live: bool,
}

/// One frame of a job in the scheduler.
#[derive(Clone, Debug, Default)]
pub struct FrameRt {
    /// Work items of the frame (every pass) durable.
    pub done: usize,
    /// Durable items per pass.
    pub pass_done: Vec<u32>,
    /// Written to its file (this coordinator's run: frames are stitched again on restart).
    pub stitched: bool,
    /// In the stitcher's hands right now.
    pub stitching: bool,
    /// The frame's estimated relMSE (progressive frames only): after each wave of an open
    /// plan, and of the stitched frame.
    pub estimated_relmse: Option<f64>,
    /// An open frame's R, G, B passes so far, the state the next wave is decided from (kept
    /// between waves: rebuilt from `tiles.bin` after a restart), and how many passes it holds.
    pub acc: Option<PassAccumulator>,
    pub acc_passes: u32,
}

/// What counting a durable item did to its frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Counted {
    /// Nothing to do yet.
    Item,
    /// Every item of the frame is durable and it gets no more passes: stitch it.
    FrameComplete,
    /// The frame's last planned pass is durable and its plan is open: decide the next wave.
    WaveComplete,
}

/// The stored settings text: the render settings, plus `frames` (the frame numbers) when the
/// job renders a list of frames. Without a list it is the settings' JSON alone, as it always was.
pub fn settings_record(settings: &RenderSettings, frames: Option<&[u32]>) -> serde_json::Result<String> {
    let mut v = serde_json::to_value(settings)?;
    if let (Some(f), Some(obj)) = (frames, v.as_object_mut()) {
        obj.insert("frames".into(), serde_json::to_value(f)?);
    }
    serde_json::to_string(&v)
}

/// A stored settings text split back into (render settings, frame list, the settings' JSON
/// sent to workers).
fn split_settings(text: &str) -> Result<(RenderSettings, Option<Vec<u32>>, Arc<str>), serde_json::Error> {
    let mut v: serde_json::Value = serde_json::from_str(text)?;
    let frames = match v.as_object_mut().and_then(|o| o.remove("frames")) {
        Some(f) => Some(serde_json::from_value::<Vec<u32>>(f)?),
        None => None,
    };
    let settings: RenderSettings = serde_json::from_value(v)?;
    let json: Arc<str> = if frames.is_some() { Arc::from(serde_json::to_string(&settings)?.as_str()) } else { Arc::from(text) };
    Ok((settings, frames, json))
}

impl JobRt {
    /// A job from its stored record; `waves` are its plan's appended waves (in any order),
    /// `done` lists the tiles already durable.
    pub fn from_record(rec: &JobRecord, waves: &[WaveRecord], done: &[TileRecord]) -> Result<JobRt, BadRecord> {
        let (settings, frame_list, settings_json) =
            split_settings(&rec.settings_json).map_err(|source| BadRecord::Settings { id: rec.id.clone(), source })?;
        let state = rec.state;
        let frame_slots: Vec<Option<u32>> = match frame_list {
            Some(list) => list.into_iter().map(Some).collect(),
            None => vec![settings.frame],
        };
        let mut plan = Plan::new(rec.width, rec.height, rec.tile_size, frame_slots, &PassRule::new(&settings));
        let mut waves = waves.to_vec();
        waves.sort_by_key(|w| w.start);
        for w in &waves {
            plan.append_wave(w).map_err(|source| BadRecord::Waves { id: rec.id.clone(), source })?;
        }
        if state.is_terminal() {
            // A finished job gets no more waves (a frame's end is not stored: it is decided
            // again, the same way, when an unfinished job resumes).
            (0..plan.frames.len()).for_each(|s| plan.close(s));
        }
        let mut tiles = vec![TileRt::new(); plan.len()];
        let mut frames: Vec<FrameRt> =
            (0..plan.frames.len()).map(|s| FrameRt { pass_done: vec![0; plan.passes(s) as usize], ..Default::default() }).collect();
        let mut stats = RenderStats::default();
        let mut n_done = 0;
        for t in done {
            if let (Some(tile), Some(item)) = (tiles.get_mut(t.idx as usize), plan.item(t.idx)) {
                if tile.state != TileState::Done {
                    tile.state = TileState::Done;
                    tile.offset = t.offset;
                    tile.len = t.len;
                    tile.crc = t.crc;
                    stats.add(&t.stats);
                    n_done += 1;
                    let f = &mut frames[item.slot as usize];
                    f.done += 1;
                    f.pass_done[item.pass as usize] += 1;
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
            settings_json,
            width: rec.width,
            height: rec.height,
            tile_size: rec.tile_size,
            plan: Arc::new(plan),
            tiles,
            frames,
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
            owner: rec.owner.clone(),
            resumed: n_done,
            leases_expired: 0,
            leases_lost: 0,
            results_fenced: 0,
            retries: 0,
            failed_tiles: 0,
            worker_failures: HashMap::new(),
            barred: HashMap::new(),
            affinity: HashMap::new(),
            stitching: false,
            waving: false,
        })
    }

    pub fn total(&self) -> usize {
        self.tiles.len()
    }

    /// Counts work item `idx` durable in its frame.
    pub fn count_frame_item(&mut self, idx: u32) -> Counted {
        let Some(item) = self.plan.item(idx).copied() else {
            return Counted::Item;
        };
        let slot = item.slot as usize;
        let f = &mut self.frames[slot];
        f.done += 1;
        f.pass_done[item.pass as usize] += 1;
        if f.done != self.plan.frame_len(slot) {
            Counted::Item
        } else if self.plan.open[slot] {
            Counted::WaveComplete
        } else {
            Counted::FrameComplete
        }
    }

    /// Undoes [`JobRt::count_frame_item`] for an item that must be rendered again (its stored
    /// bytes failed verification): its frame is no longer complete, nor written.
    pub fn uncount_frame_item(&mut self, idx: u32) {
        let Some(item) = self.plan.item(idx).copied() else {
            return;
        };
        let f = &mut self.frames[item.slot as usize];
        f.done = f.done.saturating_sub(1);
        f.pass_done[item.pass as usize] = f.pass_done[item.pass as usize].saturating_sub(1);
        f.stitched = false;
    }

    /// Whether every item of frame slot `slot` is durable and it gets no more passes.
    pub fn frame_complete(&self, slot: usize) -> bool {
        !self.plan.open[slot] && self.frames[slot].done == self.plan.frame_len(slot)
    }

    /// Open frames whose planned passes are all durable: their next wave is to be decided.
    pub fn frames_to_decide(&self) -> Vec<usize> {
        (0..self.frames.len()).filter(|&s| self.plan.open[s] && self.frames[s].done == self.plan.frame_len(s)).collect()
    }

    /// Appends a decided wave to the plan and queues its tiles.
    pub fn append_wave(&mut self, w: &WaveRecord) -> Result<(), WaveMismatch> {
        let range = Arc::make_mut(&mut self.plan).append_wave(w)?;
        self.tiles.resize(self.plan.len(), TileRt::new());
        self.frames[w.slot as usize].pass_done.push(0);
        self.queue.extend(range);
        Ok(())
    }

    /// Frames whose items are all durable and that are neither stitched nor being stitched.
    pub fn frames_to_stitch(&self) -> Vec<usize> {
        (0..self.frames.len()).filter(|&s| self.frame_complete(s) && !self.frames[s].stitched && !self.frames[s].stitching).collect()
    }

    /// Leading passes of frame slot `slot` whose every tile is durable.
    pub fn passes_done(&self, slot: usize) -> u32 {
        let f = &self.frames[slot];
        let ranges = &self.plan.pass_ranges[slot];
        ranges.iter().zip(&f.pass_done).take_while(|(r, d)| **d as usize == r.len()).count() as u32
    }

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
    /// The API token name that submitted the job: it alone (or an admin) may cancel, pause,
    /// re-prioritise or delete it. `null` on an open farm (and for jobs from before owners).
    #[schema(required = true)]
    pub owner: Option<String>,
    /// Higher first; FIFO within a priority.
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

/// Seconds since the Unix epoch.
pub fn now_unix() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}
