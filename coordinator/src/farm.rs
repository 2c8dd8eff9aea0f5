//! The farm as one value: store, scheduler and limits, opened from a data dir. `hemifarm
//! serve` puts it behind HTTP and gRPC; the scheduler benchmark drives it directly.

use crate::job::{JobRt, now_unix};
use crate::scheduler::Scheduler;
use crate::stitch;
use crate::store::JobRecord;
use crate::store::{Store, StoreError};
use sha2::{Digest, Sha256};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use hemifarm_render::RenderSettings;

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
        Limits { max_upload_bytes: 256 * 1024 * 1024, max_pixels: 8192 * 8192, max_spp: 65_536, max_triangles: 20_000_000 }
    }
}

pub struct Farm {
    pub sched: Arc<Scheduler>,
    pub store: Arc<Store>,
    pub limits: Limits,
    pub token: Option<String>,
}

impl Farm {
    /// Opens the data dir; every unfinished job resumes with its durable tiles kept.
    pub fn open(data_dir: &Path, lease_timeout: Duration, limits: Limits, token: Option<String>) -> Result<Arc<Farm>, StoreError> {
        let (store, loaded, durable) = Store::open(data_dir)?;
        let store = Arc::new(store);
        let mut jobs = Vec::new();
        for (rec, tiles) in &loaded.jobs {
            match JobRt::from_record(rec, tiles) {
                Ok(j) => {
                    if !j.state.is_terminal() {
                        tracing::info!(job = %j.id, done = j.done, total = j.total(), "resuming job");
                    }
                    jobs.push(j)
                }
                Err(e) => tracing::error!("skipping a stored job: {e}"),
            }
        }
        let st = store.clone();
        let stitcher = Box::new(move |sched: Arc<Scheduler>, id: String| {
            let store = st.clone();
            std::thread::spawn(move || {
                let result = match sched.stitch_input(&id) {
                    Some(input) => stitch::write_result(&input, &store.result_path(&id)),
                    None => return,
                };
                if let Err(e) = &result {
                    tracing::error!(job = %id, "stitching failed: {e}");
                }
                sched.on_stitched(&id, result);
            });
        });
        let sched = Scheduler::new(store.clone(), jobs, loaded.epoch, durable, lease_timeout, stitcher);
        Ok(Arc::new(Farm { sched, store, limits, token }))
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
}

impl Farm {
    /// Stores the job (committed before this returns) and starts scheduling its tiles.
    pub async fn create_job(&self, new: NewJob) -> Result<String, String> {
        let seq = self.sched.next_job_seq();
        let now = now_unix();
        let digest = Sha256::digest(format!("{seq}/{now}/{}/{}", std::process::id(), new.scene_hash));
        let id = hex::encode(&digest[..8]);
        let rec = JobRecord {
            id: id.clone(),
            seq,
            state: "queued".into(),
            priority: new.priority,
            scene_hash: new.scene_hash,
            settings_json: serde_json::to_string(&new.settings).map_err(|e| e.to_string())?,
            tile_size: new.tile_size,
            width: new.width,
            height: new.height,
            created_at: now,
            started_at: None,
            finished_at: None,
            error: None,
            triangles: new.triangles,
            warnings_json: serde_json::to_string(&new.warnings).unwrap_or_default(),
        };
        let job = JobRt::from_record(&rec, &[])?;
        match self.store.insert_job(rec).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(format!("cannot store the job: {e}")),
            Err(_) => return Err("cannot store the job: the store's writer has stopped".into()),
        }
        tracing::info!(job = %id, width = new.width, height = new.height, tiles = job.total(), priority = new.priority, "job submitted");
        self.sched.add_job(job);
        Ok(id)
    }
}
