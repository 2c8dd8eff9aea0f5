//! Persisting a job's new priority. The store's writer thread owns its connection and its
//! command set; a priority change is rare, so it takes a connection of its own (WAL lets it
//! write beside the writer; `busy_timeout` waits out the writer's transactions).

use super::{Store, StoreError};
use rusqlite::{Connection, params};

impl Store {
    /// Writes `priority` for job `id` now (blocking: call from a blocking thread). Returns
    /// whether the job was in the store.
    pub fn set_priority_now(&self, id: &str, priority: i64) -> Result<bool, StoreError> {
        let conn = Connection::open(self.dir().join("hemifarm.sqlite"))?;
        conn.pragma_update(None, "busy_timeout", 5000)?;
        let n = conn.execute("UPDATE jobs SET priority = ?1 WHERE id = ?2", params![priority, id])?;
        Ok(n > 0)
    }
}
