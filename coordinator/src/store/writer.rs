//! The store's one writer thread and its group commit: every command queued since the last
//! commit is taken at once ([`Writer::run`]); the group's tile pixels are appended to their
//! jobs' `tiles.bin` with one `writev` per job and 1,024 tiles and `fdatasync`ed
//! ([`Writer::append_tiles`]); then all the group's rows go in one SQLite transaction
//! ([`Writer::write_rows`]); only then is each tile reported durable ([`Writer::report`]). So
//! a burst of results costs one sync per job and one commit, and no tile is acknowledged
//! before both (ARCHITECTURE.md invariant 3). Kept apart from the store's API and loading
//! because this is where the durability order lives.

use super::tiles::write_all_vectored;
use super::{Cmd, Durable, StoreError, crash, io_err, sync_dir, verify};
use rusqlite::{Connection, params};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom};
use std::path::PathBuf;
use std::sync::{Arc, mpsc};

/// Where each tile of a group went: (offset, length, CRC-32), or why it could not be written.
type Placed = Vec<Result<(u64, u32, u32), Arc<StoreError>>>;

pub(super) struct Writer {
    dir: PathBuf,
    conn: Connection,
    /// Open tile files and where the next tile goes: past the file's end and past every
    /// byte a row points at (after a truncated file, rows may point past its end).
    files: HashMap<String, (File, u64)>,
    durable: mpsc::Sender<Vec<Durable>>,
}

/// Commands folded into one commit at most; bounds a commit's latency under load.
const MAX_GROUP: usize = 8192;

impl Writer {
    pub(super) fn new(dir: PathBuf, conn: Connection, durable: mpsc::Sender<Vec<Durable>>) -> Writer {
        Writer { dir, conn, files: HashMap::new(), durable }
    }

    pub(super) fn run(mut self, rx: mpsc::Receiver<Cmd>) {
        while let Ok(first) = rx.recv() {
            let mut group = vec![first];
            while group.len() < MAX_GROUP {
                match rx.try_recv() {
                    Ok(c) => group.push(c),
                    Err(_) => break,
                }
            }
            self.commit(group);
        }
    }

    fn tile_file(&mut self, job: &str) -> Result<&mut (File, u64), StoreError> {
        if !self.files.contains_key(job) {
            let dir = self.dir.join("jobs").join(job);
            std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
            let path = dir.join("tiles.bin");
            let f = OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(io_err(&path))?;
            // Bytes past the last committed tile (a crash between append and commit) are
            // never referenced; writing after them is safe. Rows may point past the file's
            // end (a truncated file: rows of finished jobs are only checked when stitched),
            // so new tiles go past those rows too, never over bytes a row points at.
            let file_len = f.metadata().map_err(io_err(&path))?.len();
            let rows_end: i64 =
                self.conn.query_row("SELECT COALESCE(MAX(offset + len), 0) FROM tiles WHERE job_id = ?1", params![job], |r| r.get(0))?;
            let len = file_len.max(rows_end as u64);
            if len == 0 {
                // A new file's directory entries must be durable too, or a crash could lose
                // the file under rows that point into it.
                sync_dir(&dir)?;
                sync_dir(&self.dir.join("jobs"))?;
            }
            self.files.insert(job.to_string(), (f, len));
        }
        Ok(self.files.get_mut(job).unwrap())
    }

    fn commit(&mut self, group: Vec<Cmd>) {
        let placed = self.append_tiles(&group);
        let db_result = self.write_rows(&group, &placed);
        self.report(group, &placed, db_result);
    }

    /// Pixels first, synced, so a committed row never points at bytes that are not there.
    /// Tiles go back to back, with one writev per job and 1024 tiles (no copying).
    fn append_tiles(&mut self, group: &[Cmd]) -> Placed {
        let mut placed: Vec<Result<(u64, u32, u32), Arc<StoreError>>> = Vec::new();
        let mut pending: Vec<(String, Vec<&[u8]>, u64)> = Vec::new();
        for cmd in group {
            if let Cmd::Tile(t) = cmd {
                let file_len = match self.tile_file(&t.job_id) {
                    Ok((_, len)) => *len,
                    Err(e) => {
                        placed.push(Err(Arc::new(e)));
                        continue;
                    }
                };
                let k = match pending.iter().position(|(j, _, _)| *j == t.job_id) {
                    Some(k) => k,
                    None => {
                        pending.push((t.job_id.clone(), Vec::new(), 0));
                        pending.len() - 1
                    }
                };
                let (_, slices, size) = &mut pending[k];
                placed.push(Ok((file_len + *size, t.pixels.len() as u32, verify::checksum(&t.pixels))));
                slices.push(&t.pixels);
                *size += t.pixels.len() as u64;
            }
        }
        let mut buffers: Vec<(String, Vec<&[u8]>, u64)> = pending;
        let mut job_errors: HashMap<String, Arc<StoreError>> = HashMap::new();
        for (job, slices, _) in buffers.iter_mut() {
            let (f, len) = self.files.get_mut(job.as_str()).expect("opened above");
            let r = f.seek(SeekFrom::Start(*len)).and_then(|_| write_all_vectored(f, slices));
            if let Err(e) = r {
                // The file may hold part of the buffer now: the next tiles go past it.
                *len = f.metadata().map_or(*len, |m| m.len().max(*len));
                let path = format!("jobs/{job}/tiles.bin");
                job_errors.insert(job.clone(), Arc::new(StoreError::Io { path, source: e }));
            }
        }
        let n_tiles = |errs: &HashMap<String, Arc<StoreError>>| -> u64 {
            buffers.iter().filter(|(j, _, _)| !errs.contains_key(j)).map(|(_, s, _)| s.len() as u64).sum()
        };
        crash::passed("append", n_tiles(&job_errors));
        for (job, _, size) in buffers.iter() {
            if job_errors.contains_key(job) {
                continue;
            }
            let (f, len) = self.files.get_mut(job.as_str()).expect("opened above");
            match f.sync_data() {
                Ok(()) => *len += *size,
                Err(e) => {
                    *len = f.metadata().map_or(*len + *size, |m| m.len().max(*len + *size));
                    let path = format!("jobs/{job}/tiles.bin");
                    job_errors.insert(job.clone(), Arc::new(StoreError::Io { path, source: e }));
                }
            }
        }
        crash::passed("sync", n_tiles(&job_errors));
        let mut k = 0;
        for cmd in group {
            if let Cmd::Tile(t) = cmd {
                if let (Ok(_), Some(e)) = (&placed[k], job_errors.get(&t.job_id)) {
                    placed[k] = Err(e.clone());
                }
                k += 1;
            }
        }
        placed
    }

    /// Every row of the group in one transaction; the jobs it deleted have their files removed
    /// once it is committed.
    fn write_rows(&mut self, group: &[Cmd], placed: &Placed) -> Result<(), rusqlite::Error> {
        let mut deleted = Vec::new();
        let db_result = (|| -> Result<(), rusqlite::Error> {
            let tx = self.conn.transaction()?;
            {
                let mut ins_tile = tx.prepare_cached(
                    "INSERT OR REPLACE INTO tiles (job_id, idx, offset, len, attempt, worker, stats, crc)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                )?;
                let mut ins_attempt = tx.prepare_cached(
                    "INSERT OR REPLACE INTO attempts
                     (id, job_id, idx, worker, started_at, ended_at, outcome, error)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                )?;
                let mut k = 0;
                for cmd in group {
                    match cmd {
                        Cmd::Tile(t) => {
                            if let Ok((off, len, crc)) = &placed[k] {
                                ins_tile.execute(params![
                                    t.job_id,
                                    t.idx,
                                    *off as i64,
                                    len,
                                    t.attempt as i64,
                                    t.worker_id,
                                    serde_json::to_string(&t.stats).unwrap_or_default(),
                                    *crc as i64,
                                ])?;
                            }
                            k += 1;
                        }
                        Cmd::Attempt(a) => {
                            ins_attempt.execute(params![
                                a.id as i64,
                                a.job_id,
                                a.idx,
                                a.worker_id,
                                a.started_at,
                                a.ended_at,
                                a.outcome,
                                a.error,
                            ])?;
                        }
                        Cmd::InsertJob(j, _) => {
                            tx.execute(
                                "INSERT INTO jobs (id, seq, state, priority, scene_hash, settings,
                                   tile_size, width, height, created_at, started_at, finished_at,
                                   error, triangles, warnings, owner)
                                 VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11,?12,?13,?14,?15,?16)",
                                params![
                                    j.id,
                                    j.seq,
                                    j.state.name(),
                                    j.priority,
                                    j.scene_hash,
                                    j.settings_json,
                                    j.tile_size,
                                    j.width,
                                    j.height,
                                    j.created_at,
                                    j.started_at,
                                    j.finished_at,
                                    j.error,
                                    j.triangles as i64,
                                    j.warnings_json,
                                    j.owner,
                                ],
                            )?;
                        }
                        Cmd::JobState { id, state, started_at, finished_at, error } => {
                            tx.execute(
                                "UPDATE jobs SET state = ?2,
                                   started_at = COALESCE(?3, started_at),
                                   finished_at = COALESCE(?4, finished_at),
                                   error = COALESCE(?5, error)
                                 WHERE id = ?1",
                                params![id, state.name(), started_at, finished_at, error],
                            )?;
                        }
                        Cmd::DeleteJob(id, _) => {
                            tx.execute("DELETE FROM tiles WHERE job_id = ?1", params![id])?;
                            tx.execute("DELETE FROM waves WHERE job_id = ?1", params![id])?;
                            tx.execute("DELETE FROM job_webhooks WHERE job_id = ?1", params![id])?;
                            tx.execute("DELETE FROM attempts WHERE job_id = ?1", params![id])?;
                            tx.execute("DELETE FROM jobs WHERE id = ?1", params![id])?;
                            deleted.push(id.clone());
                        }
                        Cmd::Barrier(_) => {}
                    }
                }
            }
            tx.commit()
        })();
        match &db_result {
            Err(e) => {
                tracing::error!("store commit failed: {e}");
                deleted.clear();
            }
            Ok(()) => crash::passed("commit", placed.iter().filter(|p| p.is_ok()).count() as u64),
        }
        for id in deleted {
            self.files.remove(&id);
            let _ = std::fs::remove_dir_all(self.dir.join("jobs").join(&id));
        }
        db_result
    }

    /// Answers every command of the group: tiles to the scheduler (durable, or the error),
    /// commits to whoever waits for them.
    fn report(&mut self, group: Vec<Cmd>, placed: &Placed, db_result: Result<(), rusqlite::Error>) {
        let db_error: Option<Arc<rusqlite::Error>> = db_result.err().map(Arc::new);
        let mut durable = Vec::new();
        let mut k = 0;
        for cmd in group {
            match cmd {
                Cmd::Tile(t) => {
                    let (offset, len, crc, error) = match &placed[k] {
                        Ok((o, l, c)) => (*o, *l, *c, db_error.as_ref().map(|e| Arc::new(StoreError::Commit(e.clone())))),
                        Err(e) => (0, 0, 0, Some(e.clone())),
                    };
                    k += 1;
                    durable.push(Durable {
                        job_id: t.job_id,
                        idx: t.idx,
                        attempt: t.attempt,
                        session: t.session,
                        worker_id: t.worker_id,
                        offset,
                        len,
                        crc,
                        stats: t.stats,
                        error,
                    });
                }
                Cmd::InsertJob(_, reply) | Cmd::Barrier(reply) | Cmd::DeleteJob(_, reply) => {
                    let _ = reply.send(match &db_error {
                        None => Ok(()),
                        Some(e) => Err(e.clone()),
                    });
                }
                _ => {}
            }
        }
        if !durable.is_empty() {
            let _ = self.durable.send(durable);
        }
    }
}
