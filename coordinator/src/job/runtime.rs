//! A job as the scheduler holds it ([`JobRt`]): its plan, every tile's state and attempt, the
//! frames' progress and accumulators, counters and statistics; built from its stored record
//! (or refused: [`BadRecord`]).

use super::record::split_settings;
use super::{Constraints, JobRecord, JobState, Plan, TileRecord, TileState, WaveMismatch, WaveRecord};
use hemifarm_render::passes::{PassAccumulator, PassRule};
use hemifarm_render::settings::RenderSettings;
use hemifarm_render::stats::RenderStats;
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::Instant;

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
    /// `after`, `max_workers` and `requires` ([`Constraints`]).
    pub constraints: Constraints,
    /// The jobs of `after` not done yet (set by the scheduler, `scheduler::dependencies`).
    pub waiting_for: Vec<String>,
    /// Why no connected worker can lease its tiles (none has every tag of `requires`), set by
    /// the scheduler (`scheduler::tags`); None when one can.
    pub unservable: Option<String>,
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

impl JobRt {
    /// A job from its stored record; `waves` are its plan's appended waves (in any order),
    /// `done` lists the tiles already durable.
    pub fn from_record(rec: &JobRecord, waves: &[WaveRecord], done: &[TileRecord]) -> Result<JobRt, BadRecord> {
        let stored = split_settings(&rec.settings_json).map_err(|source| BadRecord::Settings { id: rec.id.clone(), source })?;
        let (settings, frame_list, settings_json) = (stored.render, stored.frames, stored.json);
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
            constraints: stored.constraints,
            waiting_for: Vec::new(),
            unservable: None,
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
}
