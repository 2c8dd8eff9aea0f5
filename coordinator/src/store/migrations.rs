//! The database's schema as numbered steps. `PRAGMA user_version` holds how many have run;
//! opening a store runs the rest, each in its own transaction with the version bump, so a
//! crash mid-upgrade leaves the database at a step boundary. A schema change is a new step at the
//! end of [`STEPS`], never an edit of an old one: data dirs written by every earlier version
//! must still open.

use rusqlite::Connection;

/// Step `i` brings the schema from version `i` to `i + 1`.
const STEPS: &[&str] = &[
    // 1: the schema of the first release. `IF NOT EXISTS` because data dirs from before
    //    versioned migrations have these tables at user_version 0.
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
     CREATE TABLE IF NOT EXISTS jobs (
         id TEXT PRIMARY KEY, seq INTEGER NOT NULL, state TEXT NOT NULL, priority INTEGER NOT NULL,
         scene_hash TEXT NOT NULL, settings TEXT NOT NULL, tile_size INTEGER NOT NULL,
         width INTEGER NOT NULL, height INTEGER NOT NULL, created_at REAL NOT NULL,
         started_at REAL, finished_at REAL, error TEXT, triangles INTEGER NOT NULL,
         warnings TEXT NOT NULL);
     CREATE TABLE IF NOT EXISTS tiles (
         job_id TEXT NOT NULL, idx INTEGER NOT NULL, offset INTEGER NOT NULL, len INTEGER NOT NULL,
         attempt INTEGER NOT NULL, worker TEXT NOT NULL, stats TEXT NOT NULL,
         PRIMARY KEY (job_id, idx)) WITHOUT ROWID;
     CREATE TABLE IF NOT EXISTS attempts (
         id INTEGER PRIMARY KEY, job_id TEXT NOT NULL, idx INTEGER NOT NULL, worker TEXT NOT NULL,
         started_at REAL NOT NULL, ended_at REAL NOT NULL, outcome TEXT NOT NULL, error TEXT);
     CREATE INDEX IF NOT EXISTS attempts_job ON attempts (job_id);",
    // 2: a CRC-32 of every stored tile's bytes, checked against `tiles.bin` when the
    //    coordinator starts and when it stitches. Rows from before this step have NULL here:
    //    they cannot be verified, so an unfinished job re-renders those tiles (see
    //    `store::verify`), which costs a little work once and never stitches a torn tile.
    "ALTER TABLE tiles ADD COLUMN crc INTEGER;",
    // 3: the waves of open plans (`target_error`, `time_limit`): the passes a job appended as
    //    it went, so a restart rebuilds the same work indices (`store::waves`). `tiles` is a
    //    JSON array of positions in the pass's grid, NULL for all of them.
    "CREATE TABLE waves (
         job_id TEXT NOT NULL, start INTEGER NOT NULL, slot INTEGER NOT NULL, pass INTEGER NOT NULL,
         tiles TEXT, PRIMARY KEY (job_id, start)) WITHOUT ROWID;",
    // 4: API users (`crate::access`): named tokens, stored as their SHA-256 with a role; the
    //    audit log of mutating calls; and each job's owner (the token name that submitted it;
    //    NULL for jobs from before, or from an open farm: only an admin manages those).
    "CREATE TABLE api_tokens (
         name TEXT PRIMARY KEY, role TEXT NOT NULL, hash TEXT NOT NULL UNIQUE,
         created_at REAL NOT NULL, created_by TEXT);
     CREATE TABLE audit (
         id INTEGER PRIMARY KEY AUTOINCREMENT, at REAL NOT NULL, actor TEXT NOT NULL, role TEXT NOT NULL,
         method TEXT NOT NULL, path TEXT NOT NULL, status INTEGER NOT NULL);
     ALTER TABLE jobs ADD COLUMN owner TEXT;",
    // 5: each job's webhook (`notify_url`, `crate::webhooks`); jobs without one have no row.
    "CREATE TABLE job_webhooks (job_id TEXT PRIMARY KEY, url TEXT NOT NULL) WITHOUT ROWID;",
];

/// The schema version this build writes.
pub const VERSION: u32 = STEPS.len() as u32;

#[derive(Debug, thiserror::Error)]
pub enum MigrationError {
    #[error("the database is at schema version {found}, newer than this build's {version}: run a newer hemifarm", version = VERSION)]
    TooNew { found: u32 },
    #[error("schema step {step}: {source}")]
    Step { step: u32, source: rusqlite::Error },
    #[error(transparent)]
    Db(#[from] rusqlite::Error),
}

/// Runs every step the database has not seen; returns the version it was at.
pub fn migrate(conn: &mut Connection) -> Result<u32, MigrationError> {
    let found: u32 = conn.pragma_query_value(None, "user_version", |r| r.get(0))?;
    if found > VERSION {
        return Err(MigrationError::TooNew { found });
    }
    for (i, sql) in STEPS.iter().enumerate().skip(found as usize) {
        let step = i as u32 + 1;
        let tx = conn.transaction()?;
        tx.execute_batch(sql).map_err(|source| MigrationError::Step { step, source })?;
        tx.pragma_update(None, "user_version", step)?;
        tx.commit()?;
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn version(c: &Connection) -> u32 {
        c.pragma_query_value(None, "user_version", |r| r.get(0)).unwrap()
    }

    #[test]
    fn a_fresh_database_gets_every_step_and_a_second_open_none() {
        let mut c = Connection::open_in_memory().unwrap();
        assert_eq!(migrate(&mut c).unwrap(), 0);
        assert_eq!(version(&c), VERSION);
        c.execute("INSERT INTO meta (key, value) VALUES ('epoch', '3')", []).unwrap();
        assert_eq!(migrate(&mut c).unwrap(), VERSION);
        let epoch: String = c.query_row("SELECT value FROM meta WHERE key = 'epoch'", [], |r| r.get(0)).unwrap();
        assert_eq!(epoch, "3", "re-running kept the data");
    }

    #[test]
    fn a_database_from_before_versioning_is_adopted_with_its_rows() {
        let mut c = Connection::open_in_memory().unwrap();
        c.execute_batch(STEPS[0]).unwrap();
        c.execute("INSERT INTO meta (key, value) VALUES ('epoch', '7')", []).unwrap();
        assert_eq!(version(&c), 0);
        migrate(&mut c).unwrap();
        assert_eq!(version(&c), VERSION);
        let n: i64 = c.query_row("SELECT COUNT(*) FROM meta", [], |r| r.get(0)).unwrap();
        assert_eq!(n, 1);
    }

    #[test]
    fn a_version_1_database_keeps_its_tiles_with_no_checksum() {
        let mut c = Connection::open_in_memory().unwrap();
        c.execute_batch(STEPS[0]).unwrap();
        c.pragma_update(None, "user_version", 1).unwrap();
        c.execute("INSERT INTO tiles (job_id, idx, offset, len, attempt, worker, stats) VALUES ('j', 0, 0, 16, 1, 'w', '{}')", []).unwrap();
        assert_eq!(migrate(&mut c).unwrap(), 1);
        let crc: Option<i64> = c.query_row("SELECT crc FROM tiles WHERE job_id = 'j'", [], |r| r.get(0)).unwrap();
        assert_eq!(crc, None);
    }

    #[test]
    fn a_database_from_a_newer_build_is_refused() {
        let mut c = Connection::open_in_memory().unwrap();
        c.pragma_update(None, "user_version", VERSION + 1).unwrap();
        let e = migrate(&mut c).unwrap_err();
        assert!(matches!(e, MigrationError::TooNew { found } if found == VERSION + 1), "{e}");
        assert!(e.to_string().contains("newer"), "{e}");
    }
}
