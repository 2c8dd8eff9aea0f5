//! What the scheduler's unit tests share: a farm in a temporary data dir with the tiny scene
//! stored, fake worker sessions, helpers that wait for the messages a worker would get, and a
//! coordinator restart over the same data dir ([`Fixture::restart`]).

pub(crate) use crate::credentials::Credential;
use crate::farm::{Farm, Limits, NewJob};
pub(crate) use crate::job::{JobState, JobStatus};
pub(crate) use crate::scheduler::{BAR_AFTER, TrustLimits, WorkerInfo};
pub(crate) use hemifarm_proto::v1::{Ack, Assignment, CoordinatorMessage, TileResult, coordinator_message};
use hemifarm_render::RenderSettings;
use hemifarm_render::stats::RenderStats;
use hemifarm_render::tile::channel_names;
use std::sync::Arc;
pub(crate) use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedReceiver;

pub(crate) struct Fixture {
    pub farm: Arc<Farm>,
    pub rt: tokio::runtime::Runtime,
    pub hash: String,
    /// Removed when the fixture is dropped (after the farm, which is declared first).
    _dir: tempfile::TempDir,
}

pub(crate) fn fixture(tag: &str, lease_timeout: Duration) -> Fixture {
    let dir = tempfile::Builder::new().prefix(&format!("hemifarm-sched-{tag}-")).tempdir().unwrap();
    let farm = Farm::open(dir.path(), lease_timeout, Limits::default(), None).unwrap();
    let scene = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/scenes/tiny.gltf")).unwrap();
    let hash = farm.store.put_scene(&scene).unwrap();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    Fixture { farm, rt, hash, _dir: dir }
}

impl Fixture {
    /// A job of `size`×`size` pixels in 8×8 tiles.
    pub fn job(&self, priority: i64, size: u32) -> String {
        self.job_with(priority, size, RenderSettings::default())
    }

    /// [`Fixture::job`] with `settings` (its size and spp set by the fixture).
    pub fn job_with(&self, priority: i64, size: u32, settings: RenderSettings) -> String {
        let new = NewJob { priority, ..self.new_job(settings, size, size, None) };
        self.rt.block_on(self.farm.create_job(new)).unwrap()
    }

    /// A job of `width`×`height` pixels in 8×8 tiles submitted by `owner` (an API token's name).
    pub fn owned_job(&self, owner: &str, width: u32, height: u32) -> String {
        let new = self.new_job(RenderSettings::default(), width, height, None);
        self.rt.block_on(self.farm.create_submitted_job(new, Some(owner.into()), &crate::job::Constraints::default(), None)).unwrap()
    }

    /// A job of `size`×`size` pixels in 8×8 tiles over `frames` (the scene is not animated:
    /// the scheduler does not look).
    pub fn frames_job(&self, frames: &[u32], size: u32) -> String {
        self.frames_job_with(frames, size, RenderSettings::default())
    }

    /// [`Fixture::frames_job`] with `settings` (its size and spp set by the fixture).
    pub fn frames_job_with(&self, frames: &[u32], size: u32, settings: RenderSettings) -> String {
        let new = self.new_job(settings, size, size, Some(frames.to_vec()));
        self.rt.block_on(self.farm.create_job(new)).unwrap()
    }

    /// A job of the fixture's scene at `width`×`height`, 1 spp, in 8×8 tiles.
    fn new_job(&self, settings: RenderSettings, width: u32, height: u32, frames: Option<Vec<u32>>) -> NewJob {
        let settings = RenderSettings { width: Some(width), height: Some(height), spp: Some(1), ..settings };
        NewJob { scene_hash: self.hash.clone(), triangles: 1, warnings: vec![], settings, tile_size: 8, priority: 0, width, height, frames }
    }

    pub fn worker(&self, name: &str) -> (u64, UnboundedReceiver<CoordinatorMessage>) {
        self.worker_with_slots(name, 1)
    }

    pub fn worker_with_slots(&self, name: &str, slots: u32) -> (u64, UnboundedReceiver<CoordinatorMessage>) {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo { slots, ..WorkerInfo::in_process(name.into()) };
        (self.farm.sched.connect(info, tx, &[]), rx)
    }

    /// A coordinator restart: what is queued for the store is committed, then a new farm opens
    /// the same data dir and this fixture uses it from now on. The old farm is never called
    /// again (its sessions are dead to the new one), as after a crash past the last commit.
    pub fn restart(&mut self) {
        let _ = self.rt.block_on(self.farm.store.barrier());
        // Let the old farm's acknowledgement thread finish the batch it was handed.
        std::thread::sleep(Duration::from_millis(5));
        let lease_timeout = self.farm.sched.lease_timeout;
        self.farm = Farm::open(self._dir.path(), lease_timeout, Limits::default(), None).unwrap();
    }

    /// The stored bytes of each done tile of job `id` (every frame), by tile index, read back
    /// (and checked against their checksums) from `tiles.bin`.
    pub fn stored_tiles(&self, id: &str) -> Vec<(u32, Vec<u8>)> {
        let mut out = Vec::new();
        // Each frame's done tiles, without taking them for stitching.
        for slot in 0.. {
            let Some(input) = self.farm.sched.preview_input(id, Some(slot)) else { break };
            let file = std::fs::File::open(&input.tiles_path).unwrap();
            let len = file.metadata().unwrap().len();
            out.extend(
                input.frames[0].tiles.iter().map(|t| (t.idx, crate::store::check_tile(&file, len, t.offset, t.len, t.crc).unwrap())),
            );
        }
        out
    }

    pub fn status(&self, id: &str) -> JobStatus {
        self.farm.sched.job_status(id).unwrap()
    }

    /// Waits up to 10 s for job `id` to be done.
    pub fn wait_done(&self, id: &str) {
        let t = Instant::now();
        while self.status(id).state != JobState::Done {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", self.status(id));
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// The next message matching `f`, waiting up to 5 s (acks come from the store's thread).
pub(crate) fn next<T>(rx: &mut UnboundedReceiver<CoordinatorMessage>, mut f: impl FnMut(coordinator_message::Msg) -> Option<T>) -> T {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(5) {
        match rx.try_recv() {
            Ok(CoordinatorMessage { msg: Some(m) }) => {
                if let Some(v) = f(m) {
                    return v;
                }
            }
            Ok(_) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    panic!("no such message within 5 s");
}

pub(crate) fn assignment(rx: &mut UnboundedReceiver<CoordinatorMessage>) -> Assignment {
    next(rx, |m| match m {
        coordinator_message::Msg::Assignment(a) => Some(a),
        _ => None,
    })
}

/// Whichever of `ws` gets an assignment first, and the assignment.
pub(crate) fn any_assignment(ws: &mut [(u64, UnboundedReceiver<CoordinatorMessage>)]) -> (usize, Assignment) {
    let t = Instant::now();
    loop {
        for (i, w) in ws.iter_mut().enumerate() {
            while let Ok(m) = w.1.try_recv() {
                if let Some(coordinator_message::Msg::Assignment(a)) = m.msg {
                    return (i, a);
                }
            }
        }
        assert!(t.elapsed() < Duration::from_secs(5), "nobody got the tile");
        std::thread::sleep(Duration::from_millis(2));
    }
}

pub(crate) fn ack(rx: &mut UnboundedReceiver<CoordinatorMessage>) -> Ack {
    next(rx, |m| match m {
        coordinator_message::Msg::Ack(a) => Some(a),
        _ => None,
    })
}

/// A well-formed (black) result for an assignment.
pub(crate) fn result_for(a: &Assignment) -> TileResult {
    let r = a.rect.unwrap();
    let names: Vec<String> = channel_names(hemifarm_render::settings::Method::Path).iter().map(|s| s.to_string()).collect();
    TileResult {
        attempt_id: a.attempt_id,
        job_id: a.job_id.clone(),
        tile_index: a.tile_index,
        rect: Some(r),
        pixels: vec![0; (r.w * r.h) as usize * names.len() * 4].into(),
        channels: names,
        stats_json: serde_json::to_string(&RenderStats::default()).unwrap(),
        seconds: 0.0,
        frame: a.frame,
        pass: a.pass,
        pixel_bytes: 0,
    }
}
