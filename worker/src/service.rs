//! The gRPC side of a worker: dial the coordinator, hold one `Work` stream, render what it
//! assigns (docs/ARCHITECTURE.md, "Worker protocol").
//!
//! The worker needs only the coordinator's address. It reconnects with capped exponential
//! backoff, keeps scenes (and their BVHs) cached by (content hash, camera, frame) across
//! sessions — a frame of a scene it holds at another frame is posed from that one, so the static
//! geometry's BVH and each moving mesh's are built once per worker — renders one tile of one pass per slot with [`render_tile_pass`] on the scene posed
//! at the assignment's frame (as `hemifarm render --frame N` does) on a blocking thread, heartbeats while rendering, and
//! keeps each finished tile until the coordinator acknowledges it — a result that could not be
//! delivered because the stream broke is sent again on the next session.
//!
//! The tile's bytes are [`hemifarm_render::wire`]'s: the coordinator decodes with the same
//! module, so a tile means the same bytes on both ends.

use hemifarm_proto::v1::coordinator_client::CoordinatorClient;
use hemifarm_proto::v1::{Assignment, Hello, TileError, TileProgress, TileResult, WorkerMessage, coordinator_message, worker_message};
use hemifarm_render::passes::render_tile_pass;
use hemifarm_render::scene::{FrameTime, LoadOptions, Scene};
use hemifarm_render::settings::RenderSettings;
use hemifarm_render::wire::encode_film;
use hemifarm_render::{Rect, TileOutput};
use sha2::{Digest, Sha256};
use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{OnceCell, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel as GrpcChannel, Endpoint};

/// Scenes kept per worker; the least recently loaded one goes first. (A frame posed is its own
/// scene, so this also bounds the frames a coordinator may chunk onto one worker.)
pub const SCENE_CACHE_ENTRIES: usize = 8;
/// Backoff between connection attempts: doubling from the first to the cap.
const BACKOFF_FIRST: Duration = Duration::from_millis(100);
const BACKOFF_CAP: Duration = Duration::from_secs(5);

#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// `http://HOST:PORT` of the coordinator's gRPC listener.
    pub coordinator: String,
    /// Tiles rendered at once.
    pub slots: u32,
    pub token: Option<String>,
    /// Stable for this process, so a reconnect is recognised as the same worker.
    pub worker_id: String,
    pub hostname: String,
    /// For an `https://` coordinator: the CA to trust and the certificate to show.
    pub tls: Option<crate::connect::ClientTls>,
}

impl WorkerConfig {
    /// A config with a fresh worker id and one slot per core.
    pub fn new(coordinator: impl Into<String>) -> Self {
        let hostname = std::env::var("HOSTNAME")
            .ok()
            .or_else(|| std::fs::read_to_string("/etc/hostname").ok().map(|s| s.trim().to_string()))
            .unwrap_or_else(|| "unknown".into());
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        let digest = Sha256::digest(format!("{hostname}/{}/{nanos}", std::process::id()));
        Self {
            coordinator: coordinator.into(),
            slots: std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1),
            token: None,
            worker_id: format!("{hostname}-{}", &hex::encode(digest)[..8]),
            hostname,
            tls: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid coordinator address {0:?}: {1}")]
    Address(String, String),
    #[error("the token cannot be sent as gRPC metadata (it must be printable ASCII)")]
    Token,
    #[error("cannot connect to the coordinator: {}", crate::connect::chain(.0))]
    Connect(#[from] tonic::transport::Error),
    #[error("the coordinator refused the session: {0}")]
    Status(#[from] tonic::Status),
}

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Clone, Debug)]
pub struct Auth(Option<MetadataValue<Ascii>>);

impl Auth {
    pub fn new(token: Option<&str>) -> Result<Self, ServiceError> {
        match token {
            None => Ok(Auth(None)),
            Some(t) => format!("Bearer {t}").parse().map(|v| Auth(Some(v))).map_err(|_| ServiceError::Token),
        }
    }
}

impl Interceptor for Auth {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

type Client = CoordinatorClient<InterceptedService<GrpcChannel, Auth>>;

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
}

/// (content hash, camera, frame, fps bits): a scene posed at one frame is its own entry, with
/// its own BVHs.
type SceneKey = (String, Option<u32>, Option<u32>, Option<u32>);

#[derive(Default)]
struct SceneCache {
    cells: HashMap<SceneKey, Arc<OnceCell<Arc<Scene>>>>,
    order: VecDeque<SceneKey>,
}

impl Shared {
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

/// Connects, serves the session, reconnects with backoff — forever (until the task is
/// dropped). Returns early only for configuration errors no retry can fix.
pub async fn run(cfg: WorkerConfig) -> Result<(), ServiceError> {
    let endpoint = crate::connect::endpoint(&cfg)?;
    let auth = Auth::new(cfg.token.as_deref())?;
    let shared = Arc::new(Shared {
        cfg,
        scenes: Mutex::new(SceneCache::default()),
        unacked: Mutex::new(HashMap::new()),
        canceled: Mutex::new(HashSet::new()),
        outbox: Mutex::new(None),
        heartbeat: Mutex::new(Duration::from_secs(2)),
    });
    let mut backoff = BACKOFF_FIRST;
    loop {
        let started = Instant::now();
        match session(&shared, &endpoint, auth.clone()).await {
            Ok(()) => tracing::warn!("the coordinator closed the session; reconnecting"),
            Err(e) => tracing::warn!("{e}; retrying in {backoff:?}"),
        }
        *shared.outbox.lock().unwrap() = None;
        // A session that lasted a while was healthy: start the backoff over.
        if started.elapsed() > Duration::from_secs(10) {
            backoff = BACKOFF_FIRST;
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(BACKOFF_CAP);
    }
}

async fn session(shared: &Arc<Shared>, endpoint: &Endpoint, auth: Auth) -> Result<(), ServiceError> {
    let channel = endpoint.connect().await?;
    let mut client: Client = CoordinatorClient::with_interceptor(channel, auth)
        .max_decoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES);
    let (tx, rx) = mpsc::channel::<WorkerMessage>(4096);
    let hello = Hello {
        worker_id: shared.cfg.worker_id.clone(),
        slots: shared.cfg.slots.max(1),
        version: env!("CARGO_PKG_VERSION").to_string(),
        scene_hashes: shared.cached_hashes(),
        hostname: shared.cfg.hostname.clone(),
        unacked_attempts: shared.unacked.lock().unwrap().keys().copied().collect(),
    };
    let _ = tx.send(WorkerMessage { msg: Some(worker_message::Msg::Hello(hello)) }).await;
    let mut inbound = client.work(ReceiverStream::new(rx)).await?.into_inner();
    tracing::info!(
        coordinator = %shared.cfg.coordinator,
        worker = %shared.cfg.worker_id,
        "connected"
    );
    *shared.outbox.lock().unwrap() = Some(tx.clone());
    // Tiles finished while disconnected (or never acknowledged) go out again.
    let unacked: Vec<TileResult> = shared.unacked.lock().unwrap().values().cloned().collect();
    for r in unacked {
        let _ = tx.send(WorkerMessage { msg: Some(worker_message::Msg::Result(r)) }).await;
    }
    while let Some(msg) = inbound.message().await? {
        match msg.msg {
            Some(coordinator_message::Msg::Welcome(w)) => {
                *shared.heartbeat.lock().unwrap() = Duration::from_millis(u64::from(w.heartbeat_ms.max(50)));
            }
            Some(coordinator_message::Msg::Assignment(a)) => {
                // Every event of this tile (here and in the renderer) carries its ids.
                let span = tracing::info_span!("tile", job = %a.job_id, tile = a.tile_index, attempt = a.attempt_id, worker = %shared.cfg.worker_id);
                let task = handle_assignment(shared.clone(), client.clone(), a);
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

async fn handle_assignment(shared: Arc<Shared>, mut client: Client, a: Assignment) {
    let attempt = a.attempt_id;
    let outcome = execute(&shared, &mut client, &a).await;
    if shared.canceled.lock().unwrap().remove(&attempt) {
        // The coordinator frees the slot when it hears the canceled tile is over.
        shared.send(WorkerMessage { msg: Some(worker_message::Msg::Error(TileError { attempt_id: attempt, message: "canceled".into() })) });
        return;
    }
    match outcome {
        Ok(result) => {
            tracing::debug!(attempt, job = %a.job_id, tile = a.tile_index, "tile rendered");
            shared.unacked.lock().unwrap().insert(attempt, result.clone());
            shared.send(WorkerMessage { msg: Some(worker_message::Msg::Result(result)) });
        }
        Err(message) => {
            tracing::warn!(attempt, job = %a.job_id, tile = a.tile_index, "{message}");
            shared.send(WorkerMessage { msg: Some(worker_message::Msg::Error(TileError { attempt_id: attempt, message })) });
        }
    }
}

/// Renders one assignment; the error is the message the coordinator records.
async fn execute(shared: &Arc<Shared>, client: &mut Client, a: &Assignment) -> Result<TileResult, String> {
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
    let scene = match scene(shared, client, &a.scene_hash, settings.camera, FrameTime::from_settings(&settings)).await {
        Ok(s) => s,
        Err(e) => {
            heartbeat.abort();
            return Err(e);
        }
    };
    let rendered = tokio::task::spawn_blocking(move || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| render_tile_pass(&scene, &settings, rect, pass)))
    })
    .await;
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
async fn scene(shared: &Arc<Shared>, client: &mut Client, hash: &str, camera: Option<u32>, at: FrameTime) -> Result<Arc<Scene>, String> {
    let key = (hash.to_string(), camera, at.frame, at.fps.map(f32::to_bits));
    let cell = shared.scene_cell(&key);
    let scene = cell
        .get_or_try_init(|| async {
            if let Some(sibling) = shared.sibling(&key) {
                let posed = tokio::task::spawn_blocking(move || sibling.repose(at).map(|r| r.map(Arc::new)))
                    .await
                    .map_err(|_| "the scene loader panicked".to_string())?;
                if let Some(posed) = posed {
                    return posed.map_err(|e| format!("scene {hash}: {e}"));
                }
            }
            let bytes = crate::scene_fetch::fetch(client, hash).await?;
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
        pixels,
        stats_json: serde_json::to_string(&out.stats).unwrap_or_default(),
        seconds,
        frame: None,
        pass: 0,
    }
}
