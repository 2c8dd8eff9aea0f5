//! The `audit` table: one row per mutating API call (who, their role, what, the answer),
//! appended (and synced) once the call's answer is known, before it is sent, and read newest first by `GET /v1/audit`. Rows are
//! committed on the store's side connection (`store/side.rs`: WAL lets it write beside the tile
//! writer), so the log never waits behind a group of tiles, nor they behind it.

use super::{Store, StoreError};
use rusqlite::params;
use serde::{Deserialize, Serialize};

/// One audited call: a row of the table and an element of `GET /v1/audit`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AuditRecord {
    /// Increasing; the newest row has the highest.
    pub id: i64,
    /// Unix seconds.
    pub at: f64,
    /// The caller's token name (`anonymous` on an open farm).
    pub actor: String,
    pub role: String,
    pub method: String,
    pub path: String,
    /// The HTTP status it was answered with (403: refused by role or ownership).
    pub status: u16,
}

impl Store {
    /// Appends a row (blocking); its `id` is assigned here.
    pub fn append_audit_now(&self, r: &AuditRecord) -> Result<(), StoreError> {
        self.with_side(|c| {
            c.execute(
                "INSERT INTO audit (at, actor, role, method, path, status) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![r.at, r.actor, r.role, r.method, r.path, r.status],
            )
            .map(|_| ())
        })
    }

    /// Rows newest first, skipping `offset`, at most `limit`; and how many there are (blocking).
    pub fn audit_page(&self, limit: usize, offset: usize) -> Result<(Vec<AuditRecord>, u64), StoreError> {
        self.with_side(|c| {
            let total: i64 = c.query_row("SELECT COUNT(*) FROM audit", [], |r| r.get(0))?;
            let mut stmt =
                c.prepare_cached("SELECT id, at, actor, role, method, path, status FROM audit ORDER BY id DESC LIMIT ?1 OFFSET ?2")?;
            let rows = stmt.query_map(params![limit as i64, offset as i64], |r| {
                Ok(AuditRecord {
                    id: r.get(0)?,
                    at: r.get(1)?,
                    actor: r.get(2)?,
                    role: r.get(3)?,
                    method: r.get(4)?,
                    path: r.get(5)?,
                    status: r.get(6)?,
                })
            })?;
            Ok((rows.collect::<Result<Vec<_>, _>>()?, total as u64))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_log_keeps_every_call_newest_first_across_a_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _, _) = Store::open(dir.path()).unwrap();
        let r = |path: &str, status: u16| AuditRecord {
            id: 0,
            at: 1.0,
            actor: "ann".into(),
            role: "submitter".into(),
            method: "POST".into(),
            path: path.into(),
            status,
        };
        for (p, s) in [("/v1/jobs", 201), ("/v1/jobs/x/cancel", 403), ("/v1/tokens", 201)] {
            store.append_audit_now(&r(p, s)).unwrap();
        }
        drop(store);
        let (store, _, _) = Store::open(dir.path()).unwrap();
        let (page, total) = store.audit_page(2, 0).unwrap();
        assert_eq!(total, 3);
        assert_eq!(page.iter().map(|e| (e.path.as_str(), e.status)).collect::<Vec<_>>(), [("/v1/tokens", 201), ("/v1/jobs/x/cancel", 403)]);
        assert!(page[0].id > page[1].id);
        let (rest, _) = store.audit_page(10, 2).unwrap();
        assert_eq!(rest.len(), 1);
        assert_eq!(rest[0].path, "/v1/jobs");
    }
}
