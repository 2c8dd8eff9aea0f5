//! The job store: SQLite (WAL) for jobs, finished tiles and attempts, plain files for scenes
//! and tile pixels, all under the data dir.
//!
//! ```text
//! DATA_DIR/hemifarm.sqlite       jobs, waves (open plans' passes), tiles (finished only), attempts, meta(epoch)
//! DATA_DIR/scenes/<sha256>       submitted scenes, by content hash
//! DATA_DIR/jobs/<id>/tiles.bin   finished tiles' pixels, appended (offset/len in `tiles`)
//! DATA_DIR/jobs/<id>/result.exr  the stitched frame
//! ```
//!
//! One writer thread owns the write connection and commits in groups: it takes every command
//! queued since its last commit, appends the tiles' pixels, `fdatasync`s the tile files, then
//! commits the rows in one transaction (synchronous=FULL). Only then does it report the tiles
//! durable, and only then does the scheduler acknowledge them to workers (ARCHITECTURE.md invariant 3).
//! Grouping is what lets one SQLite file keep up with a thousand workers.
//!
//! The schema is built by numbered steps in [`migrations`] (`PRAGMA user_version`); the
//! `tiles.bin` files' writing and reading are in [`tiles`]; open plans' waves in [`waves`]; checksums and what is checked when
//! (open, stitching, serving a result) in [`verify`]; fault injection for the crash tests in
//! [`crash`].

use crate::job::JobState;
use hemifarm_render::stats::RenderStats;
use rusqlite::{Connection, OptionalExtension, params};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};

mod audit;
pub mod crash;
mod migrations;
mod priority;
mod side;
mod tiles;
mod tokens;
pub mod verify;
mod waves;
mod webhooks;
mod writer;
pub use audit::AuditRecord;
pub use tiles::{read_tile, sync_dir};
pub use tokens::TokenRecord;
pub use verify::{check_tile, verify_result, write_result_sum};
pub use webhooks::StateChange;
use writer::Writer;

pub use crate::job::{JobRecord, TileRecord, WaveRecord};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("database: {0}")]
    Db(#[from] rusqlite::Error),
    /// A commit failed; every command in its group gets the same error.
    #[error("database commit: {0}")]
    Commit(Arc<rusqlite::Error>),
    #[error("{0}")]
    Corrupt(String),
    #[error("the store's writer has stopped")]
    WriterStopped,
    #[error("database schema: {0}")]
    Migration(#[from] migrations::MigrationError),
}

/// Deletes uploads a crashed coordinator left staged (best effort: a file that cannot be
/// removed is only wasted space).
fn remove_staged_uploads(scenes: &Path) {
    let Ok(entries) = std::fs::read_dir(scenes) else { return };
    for e in entries.flatten() {
        if e.file_name().to_string_lossy().starts_with(".upload-") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

impl StoreError {
    /// The data dir is out of space: ENOSPC or EDQUOT from a file, SQLITE_FULL from the
    /// database. The API answers these with 507 rather than 500.
    pub fn is_disk_full(&self) -> bool {
        let sqlite_full = |e: &rusqlite::Error| e.sqlite_error_code() == Some(rusqlite::ErrorCode::DiskFull);
        match self {
            StoreError::Io { source, .. } => {
                matches!(source.kind(), std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded)
            }
            StoreError::Db(e) => sqlite_full(e),
            StoreError::Commit(e) => sqlite_full(e),
            _ => false,
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io { path: path.display().to_string(), source }
}

/// A tile to make durable.
#[derive(Debug)]
pub struct TileWrite {
    pub job_id: String,
    pub idx: u32,
    pub attempt: u64,
    pub session: u64,
    pub worker_id: String,
    pub pixels: bytes::Bytes,
    pub stats: RenderStats,
}

/// The writer's answer for a [`TileWrite`]: durable at `offset`, or not (`error`).
#[derive(Debug)]
pub struct Durable {
    pub job_id: String,
    pub idx: u32,
    pub attempt: u64,
    pub session: u64,
    pub worker_id: String,
    pub offset: u64,
    pub len: u32,
    /// CRC-32 of the stored bytes.
    pub crc: u32,
    pub stats: RenderStats,
    pub error: Option<Arc<StoreError>>,
}

/// One finished lease, for the attempts history.
#[derive(Debug)]
pub struct AttemptRecord {
    pub id: u64,
    pub job_id: String,
    pub idx: u32,
    pub worker_id: String,
    pub started_at: f64,
    pub ended_at: f64,
    /// done | failed | expired | lost | fenced | canceled
    pub outcome: &'static str,
    pub error: Option<String>,
}

/// A commit's answer to whoever waits for it.
type Reply = tokio::sync::oneshot::Sender<Result<(), Arc<rusqlite::Error>>>;

enum Cmd {
    Tile(TileWrite),
    Attempt(AttemptRecord),
    InsertJob(Box<JobRecord>, Reply),
    JobState { id: String, state: JobState, started_at: Option<f64>, finished_at: Option<f64>, error: Option<String> },
    DeleteJob(String, Reply),
    Barrier(Reply),
}

/// What a restarted coordinator finds.
#[derive(Debug, Default)]
pub struct Loaded {
    /// Every job, with its plan's appended waves and its finished tiles.
    pub jobs: Vec<(JobRecord, Vec<WaveRecord>, Vec<TileRecord>)>,
    /// Incremented at every open; the high bits of attempt ids, so no id is ever reused.
    pub epoch: u64,
}

/// The name of each frame's EXR in a job of several frames (and in the result tar).
pub const FRAME_FILE_PATTERN: &str = "frame_####.exr";

pub struct Store {
    dir: PathBuf,
    tx: mpsc::Sender<Cmd>,
    /// The connection audit rows, tokens, `notify_url`s and waves share (`store/side.rs`).
    side: side::SideConnection,
    /// Job state changes, to whoever subscribed (`store/webhooks.rs`).
    states: webhooks::StateFeed,
}

impl Store {
    /// Opens (or creates) the store in `dir`, loads every job, and starts the writer. Durable
    /// tiles are reported on the returned receiver.
    pub fn open(dir: &Path) -> Result<(Store, Loaded, mpsc::Receiver<Vec<Durable>>), StoreError> {
        for sub in ["scenes", "jobs"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        remove_staged_uploads(&dir.join("scenes"));
        let db = dir.join("hemifarm.sqlite");
        verify::check_database_file(dir, &db)?;
        let unreadable = |e: &dyn std::fmt::Display| {
            StoreError::Corrupt(format!(
                "cannot read the database {}: {e}. Restore hemifarm.sqlite from a backup, or move it and {} away to start an empty farm",
                db.display(),
                dir.join("jobs").display()
            ))
        };
        let mut conn = Connection::open(&db).map_err(|e| unreadable(&e))?;
        (|| -> Result<(), rusqlite::Error> {
            conn.pragma_update(None, "journal_mode", "WAL")?;
            conn.pragma_update(None, "synchronous", "FULL")?;
            conn.pragma_update(None, "busy_timeout", 5000)
        })()
        .map_err(|e| unreadable(&e))?;
        migrations::migrate(&mut conn).map_err(|e| match e {
            migrations::MigrationError::TooNew { .. } => StoreError::Migration(e),
            e => unreadable(&e),
        })?;
        let previous: Option<u64> = conn
            .query_row("SELECT value FROM meta WHERE key = 'epoch'", [], |r| r.get::<_, String>(0))
            .optional()?
            .and_then(|s| s.parse().ok());
        verify::check_job_dirs(dir, &conn, previous.is_none())?;
        verify::check_tile_rows(dir, &mut conn)?;
        let epoch = previous.unwrap_or(0) + 1;
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('epoch', ?1)
             ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            params![epoch.to_string()],
        )?;
        let jobs = load_jobs(&mut conn)?;
        let (tx, rx) = mpsc::channel();
        let (durable_tx, durable_rx) = mpsc::channel();
        let writer = Writer::new(dir.to_path_buf(), conn, durable_tx);
        std::thread::Builder::new().name("store-writer".into()).spawn(move || writer.run(rx)).map_err(io_err(dir))?;
        Ok((Store { dir: dir.to_path_buf(), tx, side: Default::default(), states: Default::default() }, Loaded { jobs, epoch }, durable_rx))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn scene_path(&self, hash: &str) -> PathBuf {
        self.dir.join("scenes").join(hash)
    }

    pub fn job_dir(&self, id: &str) -> PathBuf {
        self.dir.join("jobs").join(id)
    }

    pub fn tiles_path(&self, id: &str) -> PathBuf {
        self.job_dir(id).join("tiles.bin")
    }

    pub fn result_path(&self, id: &str) -> PathBuf {
        self.job_dir(id).join("result.exr")
    }

    /// Where uploads are staged before [`Store::put_scene_file`]: the scene folder itself, so
    /// storing one is a rename. Staged files start with `.upload-`; left-overs of a crash are
    /// removed at [`Store::open`].
    pub fn upload_dir(&self) -> PathBuf {
        self.dir.join("scenes")
    }

    /// Where frame `frame` of a job of several frames is written (`frame_####.exr`); a job of
    /// one frame writes [`Store::result_path`] instead.
    pub fn frame_result_path(&self, id: &str, frame: u32) -> PathBuf {
        self.job_dir(id).join(hemifarm_render::frames::frame_path(Path::new(FRAME_FILE_PATTERN), frame))
    }

    /// Stores a scene under its sha256 (written to a unique temporary name, synced, renamed,
    /// so a crash never leaves a truncated scene under a valid hash, and concurrent stores of
    /// the same scene never share a file). Returns the hash.
    pub fn put_scene(&self, bytes: &[u8]) -> Result<String, StoreError> {
        let hash = hex::encode(Sha256::digest(bytes));
        if self.scene_path(&hash).exists() {
            return Ok(hash);
        }
        let dir = self.upload_dir();
        let mut tmp = tempfile::Builder::new().prefix(".upload-").suffix(".tmp").tempfile_in(&dir).map_err(io_err(&dir))?;
        let tmp_path = tmp.path().to_path_buf();
        tmp.write_all(bytes).map_err(io_err(&tmp_path))?;
        self.put_scene_file(tmp, &hash)?;
        Ok(hash)
    }

    /// Stores a staged upload (a file in [`Store::upload_dir`]) whose sha256 is `hash`:
    /// synced, then renamed into place. When the scene is already stored the staged file is
    /// simply deleted; when two requests store the same scene at once, the second rename
    /// replaces identical bytes, atomically.
    pub fn put_scene_file(&self, staged: tempfile::NamedTempFile, hash: &str) -> Result<(), StoreError> {
        let path = self.scene_path(hash);
        if path.exists() {
            return Ok(());
        }
        staged.as_file().sync_all().map_err(io_err(staged.path()))?;
        staged.persist(&path).map_err(|e| StoreError::Io { path: path.display().to_string(), source: e.error })?;
        sync_dir(&self.upload_dir())?;
        Ok(())
    }

    pub fn read_scene(&self, hash: &str) -> Result<Vec<u8>, StoreError> {
        if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(StoreError::Corrupt(format!("{hash:?} is not a sha256")));
        }
        let p = self.scene_path(hash);
        std::fs::read(&p).map_err(io_err(&p))
    }

    /// Inserts a job; the receiver resolves once it is committed. Its `queued` change is
    /// published by the scheduler as it takes the job ([`Store::publish_state`]), so whoever
    /// hears it finds the job's status.
    pub async fn insert_job(&self, job: JobRecord) -> Result<(), StoreError> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.tx.send(Cmd::InsertJob(Box::new(job), tx)).map_err(|_| StoreError::WriterStopped)?;
        match rx.await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(StoreError::Commit(e)),
            Err(_) => Err(StoreError::WriterStopped),
        }
    }

    /// Tells the subscribers of a change that is already committed (a new job's first state,
    /// a deletion).
    pub(crate) fn publish_state(&self, change: StateChange) {
        self.states.publish(change);
    }

    pub fn persist_tile(&self, t: TileWrite) {
        let _ = self.tx.send(Cmd::Tile(t));
    }

    pub fn record_attempt(&self, a: AttemptRecord) {
        let _ = self.tx.send(Cmd::Attempt(a));
    }

    pub fn set_job_state(&self, id: &str, state: JobState, started_at: Option<f64>, finished_at: Option<f64>, error: Option<String>) {
        let at = finished_at.or(started_at).unwrap_or_else(crate::job::now_unix);
        self.states.publish(StateChange { job: id.to_string(), state, at, error: error.clone(), deleted: None });
        let _ = self.tx.send(Cmd::JobState { id: id.to_string(), state, started_at, finished_at, error });
    }

    /// Deletes a job's rows (committed before this resolves) and then its files.
    pub async fn delete_job(&self, id: &str) -> Result<(), StoreError> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.tx.send(Cmd::DeleteJob(id.to_string(), tx)).map_err(|_| StoreError::WriterStopped)?;
        match rx.await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(StoreError::Commit(e)),
            Err(_) => Err(StoreError::WriterStopped),
        }
    }

    /// Resolves when everything queued before it is committed.
    pub fn barrier(&self) -> tokio::sync::oneshot::Receiver<Result<(), Arc<rusqlite::Error>>> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let _ = self.tx.send(Cmd::Barrier(tx));
        rx
    }
}

fn load_jobs(conn: &mut Connection) -> Result<Vec<(JobRecord, Vec<WaveRecord>, Vec<TileRecord>)>, StoreError> {
    let mut stmt = conn.prepare(
        "SELECT id, seq, state, priority, scene_hash, settings, tile_size, width, height,
                created_at, started_at, finished_at, error, triangles, warnings, owner
         FROM jobs ORDER BY seq",
    )?;
    let jobs: Vec<JobRecord> = stmt
        .query_map([], |r| {
            Ok(JobRecord {
                id: r.get(0)?,
                seq: r.get(1)?,
                state: {
                    let s: String = r.get(2)?;
                    s.parse().map_err(|e| rusqlite::Error::FromSqlConversionFailure(2, rusqlite::types::Type::Text, Box::new(e)))?
                },
                priority: r.get(3)?,
                scene_hash: r.get(4)?,
                settings_json: r.get(5)?,
                tile_size: r.get(6)?,
                width: r.get(7)?,
                height: r.get(8)?,
                created_at: r.get(9)?,
                started_at: r.get(10)?,
                finished_at: r.get(11)?,
                error: r.get(12)?,
                triangles: r.get::<_, i64>(13)? as u64,
                warnings_json: r.get(14)?,
                owner: r.get(15)?,
            })
        })?
        .collect::<Result<_, _>>()?;
    let mut tiles_stmt = conn.prepare("SELECT idx, offset, len, stats, crc FROM tiles WHERE job_id = ?1")?;
    let mut out = Vec::with_capacity(jobs.len());
    for job in jobs {
        let tiles: Vec<TileRecord> = tiles_stmt
            .query_map(params![job.id], |r| {
                let stats: String = r.get(3)?;
                Ok(TileRecord {
                    idx: r.get(0)?,
                    offset: r.get::<_, i64>(1)? as u64,
                    len: r.get(2)?,
                    crc: r.get::<_, Option<i64>>(4)?.map(|c| c as u32),
                    stats: serde_json::from_str(&stats).unwrap_or_default(),
                })
            })?
            .collect::<Result<_, _>>()?;
        let waves = waves::load_waves(conn, &job.id)?;
        out.push((job, waves, tiles));
    }
    Ok(out)
}
