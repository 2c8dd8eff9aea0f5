//! The `api_tokens` table: the API's named tokens, each stored as its SHA-256 (hex) with its
//! role, never the token itself ([`crate::access`]). Tokens change rarely, so like a priority
//! change they take the store's side connection (`store/side.rs`) rather than a command of the
//! writer's.

use super::{Store, StoreError};
use rusqlite::params;

/// One API token as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct TokenRecord {
    pub name: String,
    /// `viewer`, `submitter` or `admin`.
    pub role: String,
    /// SHA-256 of the token, hex.
    pub hash: String,
    /// Unix seconds.
    pub created_at: f64,
    /// The caller who made it (None on an open farm).
    pub created_by: Option<String>,
}

impl Store {
    /// Every live token, oldest first (blocking).
    pub fn load_tokens(&self) -> Result<Vec<TokenRecord>, StoreError> {
        self.with_side(|conn| {
            let mut stmt = conn.prepare("SELECT name, role, hash, created_at, created_by FROM api_tokens ORDER BY created_at, name")?;
            let rows = stmt.query_map([], |r| {
                Ok(TokenRecord { name: r.get(0)?, role: r.get(1)?, hash: r.get(2)?, created_at: r.get(3)?, created_by: r.get(4)? })
            })?;
            rows.collect::<Result<Vec<_>, _>>()
        })
    }

    /// Stores a new token (blocking); false if a token of that name exists.
    pub fn insert_token_now(&self, t: &TokenRecord) -> Result<bool, StoreError> {
        let n = self.with_side(|conn| {
            conn.execute(
                "INSERT INTO api_tokens (name, role, hash, created_at, created_by) VALUES (?1, ?2, ?3, ?4, ?5)
                 ON CONFLICT(name) DO NOTHING",
                params![t.name, t.role, t.hash, t.created_at, t.created_by],
            )
        })?;
        Ok(n > 0)
    }

    /// Deletes the token named `name` (blocking); false if there was none.
    pub fn delete_token_now(&self, name: &str) -> Result<bool, StoreError> {
        Ok(self.with_side(|conn| conn.execute("DELETE FROM api_tokens WHERE name = ?1", params![name]))? > 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_survive_a_reopen_names_are_unique_and_revoked_ones_are_gone() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _, _) = Store::open(dir.path()).unwrap();
        let t = |name: &str, at: f64| TokenRecord {
            name: name.into(),
            role: "viewer".into(),
            hash: format!("{name}-hash"),
            created_at: at,
            created_by: Some("admin".into()),
        };
        assert!(store.insert_token_now(&t("b", 2.0)).unwrap());
        assert!(store.insert_token_now(&t("a", 1.0)).unwrap());
        assert!(!store.insert_token_now(&t("a", 3.0)).unwrap(), "a second token named a");
        drop(store);
        let (store, _, _) = Store::open(dir.path()).unwrap();
        assert_eq!(store.load_tokens().unwrap(), vec![t("a", 1.0), t("b", 2.0)]);
        assert!(store.delete_token_now("a").unwrap());
        assert!(!store.delete_token_now("a").unwrap());
        assert_eq!(store.load_tokens().unwrap(), vec![t("b", 2.0)]);
    }
}
