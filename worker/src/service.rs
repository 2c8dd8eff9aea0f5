//! A worker's session: dial the coordinator, hold one `Work` stream, render what it assigns
//! (docs/ARCHITECTURE.md, "Worker protocol"). The same session runs over gRPC ([`run`]: the
//! `hemifarm-worker` binary) and over the in-process channel ([`run_in_process`]: `hemifarm
//! serve`'s embedded slots), through a [`Dial`].
//!
//! The worker needs only the coordinator's address. It reconnects with capped, jittered
//! exponential backoff, keeps scenes (and their BVHs) cached by (content hash, camera, frame) across
//! sessions — a frame of a scene it holds at another frame is posed from that one, so the static
//! geometry's BVH and each moving mesh's are built once per worker — renders one tile of one pass
//! per slot with [`render_tile_pass`] on the scene posed at the assignment's frame (as `hemifarm
//! render --frame N` does) on a blocking thread, heartbeats while rendering, takes
//! [`QUEUED_PER_SLOT`] tiles per slot ahead so no slot waits for its next tile, and
//! keeps each finished tile until the coordinator acknowledges it — a result that could not be
//! delivered because the stream broke is sent again on the next session.
//!
//! The tile's bytes are [`hemifarm_render::wire`]'s: the coordinator decodes with the same
//! module, so a tile means the same bytes on both ends.

pub use crate::connect::{Auth, ServiceError, WorkerConfig};
use crate::link::{Dial, Link};
use crate::shared_scenes::SceneKey;
use crate::tile_carry::{TileCarries, TileKey};
use futures::StreamExt;
use hemifarm_proto::v1::{Assignment, Hello, TileError, TileProgress, TileResult, WorkerMessage, coordinator_message, worker_message};
use hemifarm_render::integrator::hemicache::temporal;
use hemifarm_render::passes::render_tile_pass;
use hemifarm_render::scene::{FrameTime, LoadOptions, Scene};
use hemifarm_render::settings::RenderSettings;
use hemifarm_render::wire::encode_film;
use hemifarm_render::{Rect, TileOutput};
use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{OnceCell, mpsc};

/// Scenes kept per worker; the least recently loaded one goes first. (A frame posed is its own
/// scene, so this also bounds the frames a coordinator may chunk onto one worker.)
pub const SCENE_CACHE_ENTRIES: usize = 8;
/// Tiles a worker takes beyond its slots, per slot: one waits behind each running tile, so a
/// slot starts its next tile the moment it finishes one instead of a round trip later
/// (docs/FARM_BENCHMARKS.md, "Where a tile's time goes").
pub const QUEUED_PER_SLOT: u32 = 1;
/// Backoff between connection attempts: doubling from the first to the cap.
const BACKOFF_FIRST: Duration = Duration::from_millis(100);
const BACKOFF_CAP: Duration = Duration::from_secs(5);

/// State that outlives a session: scenes, unacknowledged results, the current stream.
struct Shared {
    cfg: WorkerConfig,
    scenes: Mutex<SceneCache>,
    /// Finished tiles not yet acknowledged, by attempt id.
    unacked: Mutex<HashMap<u64, TileResult>>,
    /// Attempts the coordinator canceled while they rendered: their results are dropped.
    canceled: Mutex<HashSet<u64>>,
    /// The open session's outgoing stream, if any.
    outbox: Mutex<Option<mpsc::Sender<WorkerMessage>>>,
    heartbeat: Mutex<Duration>,
    /// One permit per slot: assignments beyond the slots (the queued ones) wait here, already
    /// heartbeating and with their scene loaded.
    slots: tokio::sync::Semaphore,
    /// Carried hemicache tiles for the next frame of their chunk (`temporal_chunk`).
    carries: Mutex<TileCarries>,
}

/// Scenes by (content hash, camera, frame, fps bits): a scene posed at one frame is its own
/// entry, with its own BVHs.
#[derive(Default)]
struct SceneCache {
    cells: HashMap<SceneKey, Arc<OnceCell<Arc<Scene>>>>,
    order: VecDeque<SceneKey>,
}

impl Shared {
    /// Keeps a finished tile until it is acknowledged and sends it (`hemifarm_proto::result_messages`:
    /// its header, then its pixels in chunks), all under the outbox's lock: no other message comes
    /// between, and `session`'s sweep when it publishes the outbox sees it either kept or sent.
    fn keep_and_send_result(&self, r: TileResult) {
        let outbox = self.outbox.lock().unwrap();
        self.unacked.lock().unwrap().insert(r.attempt_id, r.clone());
        if let Some(tx) = outbox.as_ref() {
            try_send_result(tx, &r);
        }
    }

    fn send(&self, msg: WorkerMessage) {
        let tx = self.outbox.lock().unwrap().clone();
        if let Some(tx) = tx {
            // A full or closed outbox means the session is going away; results stay in
            // `unacked` and are sent again on the next one, progress is simply dropped.
            let _ = tx.try_send(msg);
        }
    }

    fn scene_cell(&self, key: &SceneKey) -> Arc<OnceCell<Arc<Scene>>> {
        let mut cache = self.scenes.lock().unwrap();
        if let Some(c) = cache.cells.get(key) {
            return c.clone();
        }
        while cache.order.len() >= SCENE_CACHE_ENTRIES {
            if let Some(old) = cache.order.pop_front() {
                cache.cells.remove(&old);
            }
        }
        let cell = Arc::new(OnceCell::new());
        cache.cells.insert(key.clone(), cell.clone());
        cache.order.push_back(key.clone());
        cell
    }

    /// A scene this worker holds of `hash` with `camera` and `fps` at another frame, to pose
    /// `frame` from (only what moves is rebuilt; the result is the loaded frame bit for bit).
    fn sibling(&self, key: &SceneKey) -> Option<Arc<Scene>> {
        let cache = self.scenes.lock().unwrap();
        let same_shot = |k: &SceneKey| k.0 == key.0 && k.1 == key.1 && k.3 == key.3 && k.2.is_some() && k.2 != key.2;
        cache.order.iter().rev().filter(|k| same_shot(k)).find_map(|k| cache.cells.get(k)?.get().cloned())
    }

    fn cached_hashes(&self) -> Vec<String> {
        let cache = self.scenes.lock().unwrap();
        let mut v: Vec<String> = cache.cells.iter().filter(|(_, c)| c.initialized()).map(|((h, ..), _)| h.clone()).collect();
        v.sort();
        v.dedup();
        v
    }
}

/// Connects over gRPC, serves the session, reconnects with backoff — forever (until the task
/// is dropped). Returns early only for configuration errors no retry can fix.
pub async fn run(cfg: WorkerConfig) -> Result<(), ServiceError> {
    let endpoint = crate::connect::endpoint(&cfg)?;
    let auth = Auth::new(cfg.token.as_deref())?;
    run_with(cfg, Dial::Grpc { endpoint: Box::new(endpoint), auth }).await
}

/// [`run`] over the in-process channel to the coordinator of this process (`cfg.coordinator`
/// only names it in logs; `cfg.token` is the worker's credential, checked as a remote one's).
pub async fn run_in_process(cfg: WorkerConfig, dialer: crate::inproc::Dialer) -> Result<(), ServiceError> {
    let token = cfg.token.clone();
    run_with(cfg, Dial::InProcess { dialer, token }).await
}

async fn run_with(cfg: WorkerConfig, dial: Dial) -> Result<(), ServiceError> {
    let cfg_slots = cfg.slots.max(1);
    let shared = Arc::new(Shared {
        cfg,
        scenes: Mutex::new(SceneCache::default()),
        unacked: Mutex::new(HashMap::new()),
        canceled: Mutex::new(HashSet::new()),
        outbox: Mutex::new(None),
        heartbeat: Mutex::new(Duration::from_secs(2)),
        slots: tokio::sync::Semaphore::new(cfg_slots as usize),
        carries: Mutex::new(TileCarries::default()),
    });
    let mut backoff = BACKOFF_FIRST;
    loop {
        let started = Instant::now();
        match session(&shared, &dial).await {
            Ok(()) => tracing::warn!("the coordinator closed the session; reconnecting"),
            Err(e) => tracing::warn!("{e}; retrying in {backoff:?}"),
        }
        *shared.outbox.lock().unwrap() = None;
        // A session that lasted a while was healthy: start the backoff over.
        if started.elapsed() > Duration::from_secs(10) {
            backoff = BACKOFF_FIRST;
        }
        tokio::time::sleep(jittered(backoff)).await;
        backoff = (backoff * 2).min(BACKOFF_CAP);
    }
}

/// Queues a result's messages without waiting: a full outbox cuts the tile short, the coordinator
/// ends the stream, and the worker reconnects and sends it again (it stays in `unacked`).
fn try_send_result(tx: &mpsc::Sender<WorkerMessage>, r: &TileResult) {
    for m in hemifarm_proto::result_messages(r) {
        if tx.try_send(m).is_err() {
            break;
        }
    }
}

/// `d` scaled by a random factor in [0.5, 1): workers that lost one coordinator together do
/// not all dial the new one in the same instant ("equal jitter", AWS Architecture Blog,
/// "Exponential Backoff And Jitter"). The randomness is std's per-hasher random keys.
fn jittered(d: Duration) -> Duration {
    use std::hash::{BuildHasher, Hasher};
    let r = std::collections::hash_map::RandomState::new().build_hasher().finish();
    d.mul_f64(0.5 + 0.5 * (r >> 11) as f64 / (1u64 << 53) as f64)
}

async fn session(shared: &Arc<Shared>, dial: &Dial) -> Result<(), ServiceError> {
    let link = dial.connect().await?;
    let (tx, rx) = mpsc::channel::<WorkerMessage>(4096);
    let hello = Hello {
        worker_id: shared.cfg.worker_id.clone(),
        slots: shared.cfg.slots.max(1),
        version: env!("CARGO_PKG_VERSION").to_string(),
        scene_hashes: shared.cached_hashes(),
        hostname: shared.cfg.hostname.clone(),
        unacked_attempts: shared.unacked.lock().unwrap().keys().copied().collect(),
        queued: shared.cfg.slots.max(1) * QUEUED_PER_SLOT,
        tags: shared.cfg.tags.clone(),
    };
    let _ = tx.send(WorkerMessage { msg: Some(worker_message::Msg::Hello(hello)) }).await;
    let mut inbound = link.work(rx).await?;
    tracing::info!(
        coordinator = %shared.cfg.coordinator,
        worker = %shared.cfg.worker_id,
        "connected"
    );
    // Tiles finished while disconnected (or never acknowledged) go out again, awaiting room in
    // the stream (a reconnect may hold more messages than it has slots) and before the outbox is
    // published, so no other message comes between a result's header and its chunks.
    let unacked: Vec<TileResult> = shared.unacked.lock().unwrap().values().cloned().collect();
    let mut resent = HashSet::new();
    for r in unacked {
        for m in hemifarm_proto::result_messages(&r) {
            if tx.send(m).await.is_err() {
                break;
            }
        }
        resent.insert(r.attempt_id);
    }
    {
        let mut outbox = shared.outbox.lock().unwrap();
        *outbox = Some(tx.clone());
        // Tiles kept while the resend ran found no outbox: they go now, under its lock.
        let late: Vec<TileResult> = shared.unacked.lock().unwrap().values().filter(|r| !resent.contains(&r.attempt_id)).cloned().collect();
        for r in &late {
            try_send_result(&tx, r);
        }
    }
    while let Some(msg) = inbound.next().await.transpose()? {
        match msg.msg {
            Some(coordinator_message::Msg::Welcome(w)) => {
                *shared.heartbeat.lock().unwrap() = Duration::from_millis(u64::from(w.heartbeat_ms.max(50)));
            }
            Some(coordinator_message::Msg::Assignment(a)) => {
                // Every event of this tile (here and in the renderer) carries its ids.
                let span = tracing::info_span!("tile", job = %a.job_id, tile = a.tile_index, attempt = a.attempt_id, worker = %shared.cfg.worker_id);
                let task = handle_assignment(shared.clone(), link.clone(), a);
                tokio::spawn(tracing::Instrument::instrument(task, span));
            }
            Some(coordinator_message::Msg::Cancel(c)) => {
                shared.canceled.lock().unwrap().insert(c.attempt_id);
                shared.unacked.lock().unwrap().remove(&c.attempt_id);
            }
            Some(coordinator_message::Msg::Ack(a)) => {
                if !a.accepted {
                    tracing::info!(attempt = a.attempt_id, reason = %a.reason, "result not used");
                }
                shared.unacked.lock().unwrap().remove(&a.attempt_id);
            }
            None => {}
        }
    }
    Ok(())
}

async fn handle_assignment(shared: Arc<Shared>, link: Link, a: Assignment) {
    let attempt = a.attempt_id;
    let outcome = execute(&shared, &link, &a).await;
    if shared.canceled.lock().unwrap().remove(&attempt) {
        // The coordinator frees the slot when it hears the canceled tile is over.
        shared.send(WorkerMessage { msg: Some(worker_message::Msg::Error(TileError { attempt_id: attempt, message: "canceled".into() })) });
        return;
    }
    match outcome {
        Ok(result) => {
            tracing::debug!(attempt, job = %a.job_id, tile = a.tile_index, "tile rendered");
            shared.keep_and_send_result(result);
        }
        Err(message) => {
            tracing::warn!(attempt, job = %a.job_id, tile = a.tile_index, "{message}");
            shared.send(WorkerMessage { msg: Some(worker_message::Msg::Error(TileError { attempt_id: attempt, message })) });
        }
    }
}

/// Renders one assignment; the error is the message the coordinator records.
async fn execute(shared: &Arc<Shared>, link: &Link, a: &Assignment) -> Result<TileResult, String> {
    let started = Instant::now();
    let mut settings: RenderSettings = serde_json::from_str(&a.settings_json).map_err(|e| format!("settings: {e}"))?;
    if let Some(f) = a.frame {
        settings.frame = Some(f);
    }
    let pass = a.pass;
    let rect = a.rect.ok_or("assignment without a rectangle")?;
    let rect = Rect::from(rect);
    // The heartbeat: the lease stays alive while the scene loads and the tile renders.
    let hb_shared = shared.clone();
    let attempt = a.attempt_id;
    let heartbeat = tokio::spawn(async move {
        loop {
            let period = *hb_shared.heartbeat.lock().unwrap();
            tokio::time::sleep(period).await;
            hb_shared.send(WorkerMessage {
                msg: Some(worker_message::Msg::Progress(TileProgress {
                    attempt_id: attempt,
                    elapsed_ms: started.elapsed().as_millis() as u64,
                })),
            });
        }
    });
    let scene = match scene(shared, link, &a.scene_hash, settings.camera, FrameTime::from_settings(&settings)).await {
        Ok(s) => s,
        Err(e) => {
            heartbeat.abort();
            return Err(e);
        }
    };
    // A tile whose hemicache is carried across frames (`temporal_chunk`) is rendered after the
    // chunk's earlier frames of it: the same pixels as `hemifarm render --frames`, whatever
    // this worker rendered before (temporal.rs).
    let key: TileKey = (a.job_id.clone(), rect, pass);
    // Only a frame after its chunk's first continues a held state: a chunk starts empty, so the
    // state the previous chunk's last frame left is never used (it would differ from `render`).
    // (`earlier_frames` is empty without a frame.)
    let earlier = temporal::earlier_frames(&settings);
    let held = if earlier.is_empty() { None } else { settings.frame.and_then(|f| shared.carries.lock().unwrap().take(&key, f)) };
    let to_load = if held.is_some() { 0..0 } else { earlier };
    let mut chunk = Vec::new();
    for g in to_load {
        match self::scene(shared, link, &a.scene_hash, settings.camera, FrameTime { frame: Some(g), fps: settings.fps }).await {
            Ok(s) => chunk.push(s),
            Err(e) => {
                heartbeat.abort();
                return Err(e);
            }
        }
    }
    // A queued assignment starts when a slot frees; one canceled while it waited never starts.
    let permit = shared.slots.acquire().await.map_err(|_| "the worker is stopping".to_string());
    if permit.is_err() || shared.canceled.lock().unwrap().contains(&attempt) {
        heartbeat.abort();
        return Err(permit.err().unwrap_or_else(|| "canceled".into()));
    }
    let carries = shared.clone();
    let rendered = tokio::task::spawn_blocking(move || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            if !temporal::carries(&settings) {
                return render_tile_pass(&scene, &settings, rect, pass);
            }
            let scenes: Vec<&Scene> = chunk.iter().chain([&scene]).map(|s| &**s).collect();
            let (out, state) = temporal::render_tile_chunk_from(held, &scenes, &settings, rect, pass);
            carries.carries.lock().unwrap().keep(key, state);
            out
        }))
    })
    .await;
    drop(permit);
    heartbeat.abort();
    let out = match rendered {
        Ok(Ok(out)) => out,
        Ok(Err(_)) | Err(_) => return Err("the renderer panicked on this tile".into()),
    };
    let mut r = tile_result(a.attempt_id, &a.job_id, a.tile_index, &out, started.elapsed().as_secs_f64());
    (r.frame, r.pass) = (a.frame, a.pass);
    Ok(r)
}

/// The scene for `hash` posed at `at` (once per worker and frame, shared by every slot): posed
/// from another frame the worker holds, else loaded.
async fn scene(shared: &Arc<Shared>, link: &Link, hash: &str, camera: Option<u32>, at: FrameTime) -> Result<Arc<Scene>, String> {
    let key = crate::shared_scenes::key(hash, camera, at);
    let cell = shared.scene_cell(&key);
    let scene = cell
        .get_or_try_init(|| async {
            // In the coordinator's process the scene may be loaded already (shared_scenes.rs).
            if let Some(scene) = crate::shared_scenes::take(&key) {
                return Ok(scene);
            }
            if let Some(sibling) = shared.sibling(&key) {
                let posed = tokio::task::spawn_blocking(move || sibling.repose(at).map(|r| r.map(Arc::new)))
                    .await
                    .map_err(|_| "the scene loader panicked".to_string())?;
                if let Some(posed) = posed {
                    return posed.map_err(|e| format!("scene {hash}: {e}"));
                }
            }
            let bytes = crate::scene_fetch::fetch(link, hash).await?;
            let opts = LoadOptions { camera: camera.map(|c| c as usize), ..Default::default() };
            let scene = tokio::task::spawn_blocking(move || Scene::from_gltf_slice_frame(&bytes, None, &opts, at).map(Arc::new))
                .await
                .map_err(|_| "the scene loader panicked".to_string())?
                .map_err(|e| format!("scene {hash}: {e}"))?;
            Ok::<_, String>(scene)
        })
        .await?;
    Ok(scene.clone())
}

/// The wire form of a rendered tile.
pub fn tile_result(attempt_id: u64, job_id: &str, tile_index: u32, out: &TileOutput, seconds: f64) -> TileResult {
    let (channels, pixels) = encode_film(&out.film);
    let r = out.film.rect;
    TileResult {
        attempt_id,
        job_id: job_id.to_string(),
        tile_index,
        rect: Some(r.into()),
        channels,
        pixels: pixels.into(),
        stats_json: serde_json::to_string(&out.stats).unwrap_or_default(),
        seconds,
        frame: None,
        pass: 0,
        pixel_bytes: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconnect_backoff_is_jittered_within_half_to_all_of_the_step() {
        let d = Duration::from_millis(800);
        let waits: Vec<Duration> = (0..64).map(|_| jittered(d)).collect();
        assert!(waits.iter().all(|w| *w >= d / 2 && *w < d), "{waits:?}");
        // Not one fixed delay: 64 draws from [400, 800) ms are not all within 10 ms.
        let (lo, hi) = (waits.iter().min().unwrap(), waits.iter().max().unwrap());
        assert!(*hi - *lo > Duration::from_millis(10), "{lo:?}..{hi:?}");
    }
}
