//! Trust nothing on disk that was not checked: the store's verification of what it reads back.
//!
//! - Every tile row carries the CRC-32 and length of its bytes. When the store opens, the rows
//!   of unfinished jobs are checked against `tiles.bin` and the ones whose bytes are missing,
//!   short or different are dropped, so their tiles are rendered again ([`check_tile_rows`]).
//!   Stitching checks every tile it reads the same way ([`check_tile`]).
//! - A result file gets a checksum file beside it when it is written (`result.exr.crc32`,
//!   [`write_result_sum`]) and is checked before it is served ([`verify_result`]).
//! - An empty, missing or unreadable database next to job directories is refused
//!   ([`check_database_file`]): starting an empty farm over them would lose every job in silence.
//!
//! CRC-32 (the `crc32fast` crate) detects every torn write and every burst error shorter than
//! 32 bits; it guards against accidents (crashes, truncation, bad sectors), not against someone
//! who rewrites the data dir on purpose, who could rewrite the checksums as well.

use super::{StoreError, io_err};
use rusqlite::{Connection, params};
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// The checksum of a tile's or a result's bytes.
pub fn checksum(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Checks one stored tile: its `len` bytes at `offset` are there and match `crc`.
/// A row without a checksum (stored before checksums existed) is never trusted.
pub fn check_tile(file: &File, file_len: u64, offset: u64, len: u32, crc: Option<u32>) -> Result<Vec<u8>, String> {
    let Some(crc) = crc else {
        return Err("the row has no checksum (stored by an older version)".into());
    };
    let end = offset.checked_add(len as u64).ok_or("the row's offset overflows")?;
    if end > file_len {
        return Err(format!("the row points at bytes {offset}..{end}, past the end of the file ({file_len} bytes)"));
    }
    let mut buf = vec![0u8; len as usize];
    file.read_exact_at(&mut buf, offset).map_err(|e| format!("cannot read bytes {offset}..{end}: {e}"))?;
    let got = checksum(&buf);
    if got != crc {
        return Err(format!("bytes {offset}..{end} have checksum {got:08x}, the row says {crc:08x}"));
    }
    Ok(buf)
}

/// Refuses to open a database that is missing, empty or unreadable while job directories
/// exist: the jobs they hold would be forgotten and, worse, a new job could reuse their files.
pub fn check_database_file(dir: &Path, db: &Path) -> Result<(), StoreError> {
    let jobs = dir.join("jobs");
    let job_dirs = match std::fs::read_dir(&jobs) {
        Ok(rd) => rd.filter_map(|e| e.ok()).filter(|e| e.path().is_dir()).count(),
        Err(_) => 0,
    };
    if job_dirs == 0 {
        return Ok(());
    }
    let problem = match std::fs::metadata(db) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("does not exist".to_string()),
        Err(e) => Some(format!("cannot be read ({e})")),
        Ok(m) if m.len() == 0 => Some("is empty (0 bytes)".to_string()),
        Ok(_) => match File::open(db) {
            Err(e) => Some(format!("cannot be read ({e})")),
            Ok(_) => None,
        },
    };
    match problem {
        None => Ok(()),
        Some(p) => Err(refusal(db, &jobs, job_dirs, &p)),
    }
}

/// The error that tells the operator what to do about a lost database.
pub(super) fn refusal(db: &Path, jobs: &Path, job_dirs: usize, problem: &str) -> StoreError {
    StoreError::Corrupt(format!(
        "refusing to start: the database {} {problem}, but {} holds {job_dirs} job director{}. \
         Restore hemifarm.sqlite from a backup, or move {} away to start an empty farm",
        db.display(),
        jobs.display(),
        if job_dirs == 1 { "y" } else { "ies" },
        jobs.display()
    ))
}

/// After migrating: a database that has never been opened before (`fresh`: no epoch recorded)
/// beside job directories is refused like an empty file. In a database with a history,
/// directories of jobs it does not know are leftovers of a deletion interrupted between its
/// commit and the file removal; they are removed.
pub(super) fn check_job_dirs(dir: &Path, conn: &Connection, fresh: bool) -> Result<(), StoreError> {
    let jobs = dir.join("jobs");
    let mut stray: Vec<PathBuf> = Vec::new();
    let rd = std::fs::read_dir(&jobs).map_err(io_err(&jobs))?;
    let mut stmt = conn.prepare("SELECT 1 FROM jobs WHERE id = ?1")?;
    for e in rd.filter_map(|e| e.ok()) {
        let p = e.path();
        if !p.is_dir() {
            continue;
        }
        let name = e.file_name().to_string_lossy().to_string();
        if !stmt.exists(params![name])? {
            stray.push(p);
        }
    }
    if stray.is_empty() {
        return Ok(());
    }
    if fresh {
        return Err(refusal(&dir.join("hemifarm.sqlite"), &jobs, stray.len(), "holds no jobs and was never opened before"));
    }
    for p in stray {
        tracing::warn!(path = %p.display(), "removing the files of a job the database does not know (an interrupted deletion)");
        std::fs::remove_dir_all(&p).map_err(io_err(&p))?;
    }
    Ok(())
}

/// What [`check_tile_rows`] dropped.
#[derive(Debug, Default)]
pub struct Dropped {
    /// (job id, tile index, why).
    pub rows: Vec<(String, u32, String)>,
}

/// Checks every tile row of every unfinished job against its `tiles.bin` and deletes the rows
/// that fail (one transaction), so those tiles are queued again. Finished jobs are not read
/// here: their tiles matter only if their result must be stitched again, and stitching checks
/// them ([`check_tile`]).
pub(super) fn check_tile_rows(dir: &Path, conn: &mut Connection) -> Result<Dropped, StoreError> {
    let mut dropped = Dropped::default();
    let unfinished: Vec<String> = {
        let mut stmt = conn.prepare("SELECT id FROM jobs WHERE state IN ('queued', 'running')")?;
        stmt.query_map([], |r| r.get(0))?.collect::<Result<_, _>>()?
    };
    for id in unfinished {
        let rows: Vec<(u32, u64, u32, Option<u32>)> = {
            let mut stmt = conn.prepare_cached("SELECT idx, offset, len, crc FROM tiles WHERE job_id = ?1")?;
            stmt.query_map(params![id], |r| {
                Ok((r.get(0)?, r.get::<_, i64>(1)? as u64, r.get(2)?, r.get::<_, Option<i64>>(3)?.map(|c| c as u32)))
            })?
            .collect::<Result<_, _>>()?
        };
        if rows.is_empty() {
            continue;
        }
        let path = dir.join("jobs").join(&id).join("tiles.bin");
        let file = File::open(&path);
        let file_len = file.as_ref().ok().and_then(|f| f.metadata().ok()).map_or(0, |m| m.len());
        for (idx, offset, len, crc) in rows {
            let verdict = match &file {
                Ok(f) => check_tile(f, file_len, offset, len, crc).map(|_| ()),
                Err(e) => Err(format!("cannot open it: {e}")),
            };
            if let Err(why) = verdict {
                dropped.rows.push((id.clone(), idx, why));
            }
        }
    }
    if !dropped.rows.is_empty() {
        let tx = conn.transaction()?;
        {
            let mut del = tx.prepare_cached("DELETE FROM tiles WHERE job_id = ?1 AND idx = ?2")?;
            for (id, idx, why) in &dropped.rows {
                tracing::warn!(job = %id, tile = idx, "stored tile fails verification, rendering it again: jobs/{id}/tiles.bin: {why}");
                del.execute(params![id, idx])?;
            }
        }
        tx.commit()?;
    }
    Ok(dropped)
}

/// CRC-32 and length of a file, read in 1 MiB pieces (a 16384×16384 frame's EXR is gigabytes:
/// never read whole).
fn file_checksum(path: &Path) -> std::io::Result<(u32, u64)> {
    use std::io::Read;
    let mut f = File::open(path)?;
    let (mut h, mut len) = (crc32fast::Hasher::new(), 0u64);
    let mut buf = vec![0u8; 1 << 20];
    loop {
        match f.read(&mut buf) {
            Ok(0) => return Ok((h.finalize(), len)),
            Ok(n) => {
                h.update(&buf[..n]);
                len += n as u64;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

/// The checksum file of a result: `result.exr` → `result.exr.crc32`.
pub fn result_sum_path(result: &Path) -> PathBuf {
    let mut name = result.file_name().unwrap_or_default().to_os_string();
    name.push(".crc32");
    result.with_file_name(name)
}

/// Writes the checksum of `written` (a finished temporary result, synced) as the checksum
/// file of `result`, atomically (temporary name, sync, rename). Called before `written` is
/// renamed to `result`: a crash in between leaves a checksum that the old file fails, so it is
/// stitched again, never served unchecked.
pub fn write_result_sum(written: &Path, result: &Path) -> Result<(), StoreError> {
    let (crc, len) = file_checksum(written).map_err(io_err(written))?;
    let sum = result_sum_path(result);
    let tmp = sum.with_extension("crc32.partial");
    let line = format!("crc32 {crc:08x} len {len}\n");
    let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(line.as_bytes()).and_then(|_| f.sync_all()).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, &sum).map_err(io_err(&sum))?;
    Ok(())
}

/// Checks a result file against its checksum file. A result from before checksums existed
/// (no checksum file) is decoded in full instead, and gets its checksum file if it decodes.
pub fn verify_result(result: &Path) -> Result<(), String> {
    let (got, size) = file_checksum(result).map_err(|e| format!("{}: {e}", result.display()))?;
    let sum_path = result_sum_path(result);
    let text = match std::fs::read_to_string(&sum_path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            hemifarm_render::film::Film::read_exr(result)
                .map_err(|e| format!("{} has no checksum and does not decode: {e}", result.display()))?;
            write_result_sum(result, result).map_err(|e| e.to_string())?;
            return Ok(());
        }
        Err(e) => return Err(format!("{}: {e}", sum_path.display())),
    };
    let parsed = (|| {
        let mut w = text.split_whitespace();
        let (Some("crc32"), Some(crc), Some("len"), Some(len)) = (w.next(), w.next(), w.next(), w.next()) else {
            return None;
        };
        Some((u32::from_str_radix(crc, 16).ok()?, len.parse::<u64>().ok()?))
    })();
    let Some((crc, len)) = parsed else {
        return Err(format!("{} is not a checksum file", sum_path.display()));
    };
    if size != len {
        return Err(format!("{} is {size} bytes, {len} were written", result.display()));
    }
    if got != crc {
        return Err(format!("{} has checksum {got:08x}, {crc:08x} was written", result.display()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tile_is_checked_for_presence_length_and_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tiles.bin");
        std::fs::write(&p, b"0123456789abcdef").unwrap();
        let f = File::open(&p).unwrap();
        let crc = checksum(b"4567");
        assert_eq!(check_tile(&f, 16, 4, 4, Some(crc)).unwrap(), b"4567");
        assert!(check_tile(&f, 16, 4, 4, None).unwrap_err().contains("no checksum"));
        assert!(check_tile(&f, 16, 5, 4, Some(crc)).unwrap_err().contains("checksum"));
        assert!(check_tile(&f, 16, 14, 4, Some(crc)).unwrap_err().contains("past the end"));
        assert!(check_tile(&f, 16, u64::MAX, 4, Some(crc)).unwrap_err().contains("overflows"));
    }

    #[test]
    fn a_result_is_served_only_if_it_matches_its_checksum() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join("result.partial.exr");
        let out = dir.path().join("result.exr");
        std::fs::write(&tmp, vec![7u8; 1000]).unwrap();
        write_result_sum(&tmp, &out).unwrap();
        std::fs::rename(&tmp, &out).unwrap();
        verify_result(&out).unwrap();
        std::fs::write(&out, vec![7u8; 500]).unwrap();
        assert!(verify_result(&out).unwrap_err().contains("500 bytes, 1000 were written"));
        let mut b = vec![7u8; 1000];
        b[10] = 8;
        std::fs::write(&out, b).unwrap();
        assert!(verify_result(&out).unwrap_err().contains("checksum"));
        // No checksum file and not an EXR: refused.
        std::fs::remove_file(result_sum_path(&out)).unwrap();
        assert!(verify_result(&out).unwrap_err().contains("does not decode"));
    }

    #[test]
    fn an_empty_database_beside_job_directories_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("hemifarm.sqlite");
        check_database_file(dir.path(), &db).unwrap();
        std::fs::create_dir_all(dir.path().join("jobs/abc")).unwrap();
        let e = check_database_file(dir.path(), &db).unwrap_err().to_string();
        assert!(e.contains("does not exist") && e.contains("Restore hemifarm.sqlite") && e.contains("move"), "{e}");
        std::fs::write(&db, b"").unwrap();
        let e = check_database_file(dir.path(), &db).unwrap_err().to_string();
        assert!(e.contains("is empty (0 bytes)") && e.contains("1 job directory"), "{e}");
    }
}
