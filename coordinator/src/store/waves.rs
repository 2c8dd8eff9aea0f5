//! The `waves` table: the passes an open plan (`target_error`, `time_limit`) appended as it
//! went, one row per wave. A wave is committed before any of its tiles is queued, so every
//! stored tile row points into a plan the store can rebuild, and a restarted coordinator
//! replays the same waves at the same work indices ([`crate::job::Plan::append_wave`]).
//!
//! Waves are rare (one per frame and pass) and their decision runs on a thread of its own, so
//! they take the store's side connection (`store/side.rs`) rather than a command of the
//! writer's.

use super::{Store, StoreError};
use crate::job::WaveRecord;
use rusqlite::{Connection, params};

impl Store {
    /// Commits `waves` of job `id` (blocking: call from a blocking thread). Returns once they
    /// are durable.
    pub fn append_waves_now(&self, id: &str, waves: &[WaveRecord]) -> Result<(), StoreError> {
        self.with_side(|conn| {
            let tx = conn.transaction()?;
            {
                let mut ins = tx.prepare("INSERT INTO waves (job_id, start, slot, pass, tiles) VALUES (?1, ?2, ?3, ?4, ?5)")?;
                for w in waves {
                    let tiles = w.tiles.as_ref().map(|t| serde_json::to_string(t).unwrap_or_default());
                    ins.execute(params![id, w.start, w.slot, w.pass, tiles])?;
                }
            }
            tx.commit()
        })
    }
}

/// The stored waves of job `id`, in plan order.
pub(super) fn load_waves(conn: &Connection, id: &str) -> Result<Vec<WaveRecord>, StoreError> {
    let mut stmt = conn.prepare_cached("SELECT start, slot, pass, tiles FROM waves WHERE job_id = ?1 ORDER BY start")?;
    let rows = stmt.query_map(params![id], |r| {
        let tiles: Option<String> = r.get(3)?;
        let tiles = match tiles {
            None => None,
            Some(t) => Some(
                serde_json::from_str::<Vec<u32>>(&t)
                    .map_err(|e| rusqlite::Error::FromSqlConversionFailure(3, rusqlite::types::Type::Text, Box::new(e)))?,
            ),
        };
        Ok(WaveRecord { start: r.get(0)?, slot: r.get(1)?, pass: r.get(2)?, tiles })
    })?;
    Ok(rows.collect::<Result<Vec<WaveRecord>, rusqlite::Error>>()?)
}

#[cfg(test)]
mod tests {
    use crate::job::WaveRecord;
    use crate::store::Store;

    #[test]
    fn waves_survive_a_reopen_in_plan_order_and_go_with_their_job() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _, _) = Store::open(dir.path()).unwrap();
        let waves =
            [WaveRecord { slot: 1, pass: 1, start: 40, tiles: Some(vec![2, 5]) }, WaveRecord { slot: 0, pass: 1, start: 32, tiles: None }];
        store.append_waves_now("j", &waves).unwrap();
        drop(store);
        let (_store, _, _) = Store::open(dir.path()).unwrap();
        let conn = rusqlite::Connection::open(dir.path().join("hemifarm.sqlite")).unwrap();
        assert_eq!(super::load_waves(&conn, "j").unwrap(), vec![waves[1].clone(), waves[0].clone()]);
        assert!(super::load_waves(&conn, "other").unwrap().is_empty());
    }
}
