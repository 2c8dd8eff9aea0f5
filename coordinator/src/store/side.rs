//! The store's side connection: the one the rare writes and reads outside the writer's command
//! set share (audit rows, API tokens, `notify_url`s, an open plan's waves). WAL lets it write
//! beside the writer's connection, so none of them waits behind a group of tiles, nor they
//! behind it; `busy_timeout` waits out the writer's transactions, and `synchronous=FULL` makes
//! each commit durable before it returns, as the writer's are. Opened on first use and kept.

use super::{Store, StoreError};
use rusqlite::Connection;
use std::sync::Mutex;

/// The side connection, opened on first use.
#[derive(Default)]
pub struct SideConnection {
    conn: Mutex<Option<Connection>>,
}

impl std::fmt::Debug for SideConnection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SideConnection")
    }
}

impl Store {
    /// Runs `f` on the side connection (blocking: call from a blocking thread).
    pub(super) fn with_side<T>(&self, f: impl FnOnce(&mut Connection) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        let mut guard = self.side.conn.lock().unwrap_or_else(|e| e.into_inner());
        if guard.is_none() {
            let conn = Connection::open(self.dir().join("hemifarm.sqlite"))?;
            conn.pragma_update(None, "busy_timeout", 5000)?;
            conn.pragma_update(None, "synchronous", "FULL")?;
            *guard = Some(conn);
        }
        Ok(f(guard.as_mut().expect("opened above"))?)
    }
}
