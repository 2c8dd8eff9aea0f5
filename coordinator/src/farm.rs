//! The farm as one value: store, scheduler and limits, opened from a data dir. `hemifarm
//! serve` puts it behind HTTP and gRPC; the scheduler benchmark drives it directly.

use crate::credentials::Credentials;
use crate::job::{BadRecord, Constraints, JobRt, JobState, now_unix};
use crate::metrics::Metrics;
use crate::scheduler::Scheduler;
use crate::store::JobRecord;
use crate::store::{Store, StoreError};
use crate::{stitch, waves};
use hemifarm_render::RenderSettings;
use sha2::{Digest, Sha256};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

/// Why the farm could not do what it was asked.
#[derive(Debug, thiserror::Error)]
pub enum FarmError {
    #[error("cannot store the job: {0}")]
    Store(#[from] StoreError),
    #[error(transparent)]
    Record(#[from] BadRecord),
    #[error("cannot encode the settings: {0}")]
    Settings(#[from] serde_json::Error),
}

/// What one request may ask for.
#[derive(Clone, Debug)]
pub struct Limits {
    pub max_upload_bytes: usize,
    pub max_pixels: u64,
    pub max_spp: u32,
    pub max_triangles: usize,
}

impl Default for Limits {
    fn default() -> Self {
        use crate::limits::*;
        Limits {
            max_upload_bytes: DEFAULT_MAX_UPLOAD_MB * 1024 * 1024,
            max_pixels: DEFAULT_MAX_PIXELS,
            max_spp: DEFAULT_MAX_SPP,
            max_triangles: DEFAULT_MAX_TRIANGLES,
        }
    }
}

pub struct Farm {
    pub sched: Arc<Scheduler>,
    pub store: Arc<Store>,
    /// This farm's counters and histograms (not shared with any other farm in the process).
    pub metrics: Arc<Metrics>,
    pub limits: Limits,
    /// The API token and the worker credentials, apart (`crate::credentials`).
    pub credentials: Credentials,
    /// This process runs workers (`serve --local-workers`): scenes loaded to validate a
    /// submission are handed to them (`hemifarm_worker::shared_scenes`).
    pub local_workers: std::sync::atomic::AtomicBool,
    /// Who may use the HTTP API: the farm token and the API tokens ([`crate::access`]).
    pub access: crate::access::Access,
    /// Each job's `notify_url`, the farm-wide webhooks and their deliveries ([`crate::webhooks`]).
    pub webhooks: crate::webhooks::Webhooks,
}

impl Farm {
    /// Opens the data dir; every unfinished job resumes with its durable tiles kept.
    pub fn open(data_dir: &Path, lease_timeout: Duration, limits: Limits, token: Option<String>) -> Result<Arc<Farm>, StoreError> {
        Farm::open_with(data_dir, lease_timeout, limits, Credentials::new(token, &[]))
    }

    /// [`Farm::open`] with worker credentials apart from the API token.
    pub fn open_with(data_dir: &Path, lease_timeout: Duration, limits: Limits, credentials: Credentials) -> Result<Arc<Farm>, StoreError> {
        let (store, loaded, durable) = Store::open(data_dir)?;
        let store = Arc::new(store);
        let mut jobs = Vec::new();
        for (rec, waves, tiles) in &loaded.jobs {
            match JobRt::from_record(rec, waves, tiles) {
                Ok(j) => {
                    if !j.state.is_terminal() {
                        tracing::info!(job = %j.id, done = j.done, total = j.total(), "resuming job");
                    }
                    jobs.push(j)
                }
                Err(e) => tracing::error!("skipping a stored job: {e}"),
            }
        }
        let stitcher = Box::new(move |sched: Arc<Scheduler>, id: String| {
            std::thread::spawn(move || {
                let result = match sched.stitch_input(&id) {
                    Some(input) => stitch::write_frames(&input),
                    None => return,
                };
                if let Err(e) = &result {
                    tracing::error!(job = %id, "stitching failed: {e}");
                }
                sched.on_stitched(&id, result);
            });
        });
        let wave_store = store.clone();
        let waver = Box::new(move |sched: Arc<Scheduler>, id: String| {
            let store = wave_store.clone();
            std::thread::spawn(move || {
                let Some(input) = sched.wave_input(&id) else {
                    return;
                };
                let result = waves::decide_and_store(&store, &id, input, now_unix());
                if let Err(e) = &result {
                    tracing::error!(job = %id, "deciding the next pass failed: {e}");
                }
                sched.on_waves(&id, result);
            });
        });
        let access = crate::access::Access::new(credentials.api().map(String::from), store.load_tokens()?);
        let webhooks = crate::webhooks::Webhooks::new(store.load_notify_urls()?);
        let metrics = Arc::new(Metrics::new());
        let sched = Scheduler::new(store.clone(), jobs, durable, lease_timeout, stitcher, waver, metrics.clone());
        Ok(Arc::new(Farm { sched, store, metrics, limits, credentials, local_workers: Default::default(), access, webhooks }))
    }
}

impl Farm {
    /// `j` with its webhook deliveries filled in: the scheduler's statuses leave them out
    /// (they live in [`crate::webhooks`]), so every status the API shows goes through here.
    pub fn with_webhooks(&self, mut j: crate::job::JobStatus) -> crate::job::JobStatus {
        j.webhooks = self.webhooks.status(&j.id);
        j
    }

    /// Hands `scene`, loaded from the stored scene `hash` at the rest pose with `settings`'
    /// camera and fps to validate a submission, to this process's workers, when there are
    /// any and the job renders that very scene (one frame, no `frame` set): they render it
    /// without fetching and loading it again.
    pub fn offer_scene(&self, hash: &str, settings: &RenderSettings, one_frame: bool, scene: hemifarm_render::Scene) {
        if !self.local_workers.load(std::sync::atomic::Ordering::Relaxed) || !one_frame || settings.frame.is_some() {
            return;
        }
        let at = hemifarm_render::FrameTime::from_settings(settings);
        hemifarm_worker::shared_scenes::offer(hemifarm_worker::shared_scenes::key(hash, settings.camera, at), Arc::new(scene));
    }
}

/// A validated job, ready to store and schedule.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub scene_hash: String,
    pub triangles: u64,
    pub warnings: Vec<String>,
    pub settings: RenderSettings,
    pub tile_size: u32,
    pub priority: i64,
    pub width: u32,
    pub height: u32,
    /// The frames of a job given `frames` (None: one frame, the settings' `frame` or the rest pose).
    pub frames: Option<Vec<u32>>,
}

impl Farm {
    /// Stores the job (committed before this returns) and starts scheduling its tiles.
    pub async fn create_job(&self, new: NewJob) -> Result<String, FarmError> {
        self.create_submitted_job(new, None, &Constraints::default(), None).await
    }

    /// [`Farm::create_job`] for the API caller named `owner`, with scheduling constraints
    /// (`after`, `max_workers`, `requires`) and a webhook: `notify_url` (checked by the caller)
    /// is told of every state change, from `queued` on.
    pub async fn create_submitted_job(
        &self,
        new: NewJob,
        owner: Option<String>,
        constraints: &Constraints,
        notify_url: Option<reqwest::Url>,
    ) -> Result<String, FarmError> {
        let seq = self.sched.next_job_seq();
        let now = now_unix();
        let digest = Sha256::digest(format!("{seq}/{now}/{}/{}", std::process::id(), new.scene_hash));
        let id = hex::encode(&digest[..8]);
        let rec = JobRecord {
            id: id.clone(),
            seq,
            state: JobState::Queued,
            priority: new.priority,
            scene_hash: new.scene_hash,
            settings_json: crate::job::settings_record(&new.settings, new.frames.as_deref(), constraints)?,
            tile_size: new.tile_size,
            width: new.width,
            height: new.height,
            created_at: now,
            started_at: None,
            finished_at: None,
            error: None,
            triangles: new.triangles,
            warnings_json: serde_json::to_string(&new.warnings).unwrap_or_default(),
            owner,
        };
        let job = JobRt::from_record(&rec, &[], &[])?;
        if let Some(url) = notify_url {
            let (store, job_id, text) = (self.store.clone(), id.clone(), url.to_string());
            tokio::task::spawn_blocking(move || store.insert_notify_url_now(&job_id, &text))
                .await
                .map_err(|_| StoreError::WriterStopped)??;
            self.webhooks.register(&id, url);
        }
        self.store.insert_job(rec).await?;
        tracing::info!(job = %id, width = new.width, height = new.height, tiles = job.total(), priority = new.priority, "job submitted");
        self.sched.add_job(job);
        Ok(id)
    }
}
