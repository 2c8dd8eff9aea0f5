//! Who may use the HTTP API, and as whom: named API tokens, each with a [`Role`], stored as
//! their SHA-256 only (`store/tokens.rs`), and the farm token of `serve --token`, which is an
//! admin named [`FARM_TOKEN_NAME`]. What each role may do per route is `http/policy.rs`.
//!
//! A farm with neither a `--token` nor any API token is *open*: every caller is an anonymous
//! admin, exactly as before API users existed. Worker credentials are not here: the gRPC
//! endpoint checks the farm token (and its own worker credentials), never these.
//!
//! Tokens are 160 random bits from the OS, so a single SHA-256 is the right hash (as GitHub
//! stores its tokens): a slow password hash defends guessable secrets, and these are not
//! guessable; the hash means a copy of the database holds no usable token.

use crate::store::TokenRecord;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::RwLock;
use utoipa::ToSchema;

/// The name `serve --token`'s caller goes by (owner of the jobs it submits; reserved).
pub const FARM_TOKEN_NAME: &str = "admin";

/// What a token may do, each role all that the one before it may: `viewer` reads everything
/// but tokens and the audit log; `submitter` also submits jobs and manages its own; `admin`
/// manages every job, the workers, the tokens and reads the audit log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Viewer,
    Submitter,
    Admin,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Submitter => "submitter",
            Role::Admin => "admin",
        }
    }

    pub fn parse(s: &str) -> Option<Role> {
        [Role::Viewer, Role::Submitter, Role::Admin].into_iter().find(|r| r.name() == s)
    }
}

/// Who made a request: a token's name and role, or (`name` None) anyone, on an open farm.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Caller {
    pub name: Option<String>,
    pub role: Role,
}

impl Caller {
    /// The caller of an open farm.
    pub fn anonymous() -> Caller {
        Caller { name: None, role: Role::Admin }
    }

    /// How the audit log and refusals name the caller.
    pub fn label(&self) -> &str {
        self.name.as_deref().unwrap_or("anonymous")
    }

    /// Whether the caller may change a job owned by `owner`: an admin any job, a submitter its own.
    pub fn may_manage(&self, owner: Option<&str>) -> bool {
        self.role == Role::Admin || (self.role >= Role::Submitter && self.name.is_some() && self.name.as_deref() == owner)
    }
}

/// Why a request has no caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unidentified {
    /// No `Authorization: Bearer` header on a farm that needs one.
    Missing,
    /// A token that is neither the farm token nor a live API token.
    Wrong,
}

/// The farm token and the live API tokens, by hash (no `Debug`: it holds the farm token).
pub struct Access {
    farm_token: Option<String>,
    tokens: RwLock<HashMap<[u8; 32], (String, Role)>>,
}

/// SHA-256 of a token: the key it is stored and looked up by.
pub fn token_hash(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

/// A fresh API token: `hft_` and 160 random bits in hex.
pub fn new_token() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 20];
    getrandom::fill(&mut bytes)?;
    Ok(format!("hft_{}", hex::encode(bytes)))
}

/// A fresh token named `name` with `role`, made now by `created_by`: the token (shown once),
/// its hash (what [`Access::add`] takes) and its row. The caller stores the row and adds it.
pub fn mint(name: &str, role: Role, created_by: Option<String>) -> Result<(String, [u8; 32], TokenRecord), getrandom::Error> {
    let token = new_token()?;
    let hash = token_hash(&token);
    let rec = TokenRecord {
        name: name.to_string(),
        role: role.name().to_string(),
        hash: hex::encode(hash),
        created_at: crate::job::now_unix(),
        created_by,
    };
    Ok((token, hash, rec))
}

/// A token name: 1 to 64 of letters, digits, '.', '_', '-', starting with a letter or digit
/// (it goes into URLs: `/v1/tokens/{name}`); not [`FARM_TOKEN_NAME`].
pub fn check_name(name: &str) -> Result<(), String> {
    let first_ok = name.chars().next().is_some_and(|c| c.is_ascii_alphanumeric());
    if !first_ok || name.len() > 64 || !name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)) {
        return Err(format!("token name {name:?} must be 1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit"));
    }
    if name == FARM_TOKEN_NAME {
        return Err(format!("the name {FARM_TOKEN_NAME:?} is serve --token's; choose another"));
    }
    Ok(())
}

impl Access {
    /// The farm token (if any) and the stored tokens (rows with an unknown role or a bad hash
    /// are skipped with a log line: they can never match).
    pub fn new(farm_token: Option<String>, stored: Vec<TokenRecord>) -> Access {
        let mut tokens = HashMap::new();
        for t in stored {
            let hash = hex::decode(&t.hash).ok().and_then(|h| <[u8; 32]>::try_from(h).ok());
            match (hash, Role::parse(&t.role)) {
                (Some(h), Some(role)) => {
                    tokens.insert(h, (t.name, role));
                }
                _ => tracing::error!(token = %t.name, "skipping a stored API token with a bad hash or role {:?}", t.role),
            }
        }
        Access { farm_token: farm_token.filter(|t| !t.is_empty()), tokens: RwLock::new(tokens) }
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, HashMap<[u8; 32], (String, Role)>> {
        self.tokens.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, HashMap<[u8; 32], (String, Role)>> {
        self.tokens.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Open: no farm token and no API token, so every caller is an anonymous admin.
    pub fn is_open(&self) -> bool {
        self.farm_token.is_none() && self.read().is_empty()
    }

    pub fn has_farm_token(&self) -> bool {
        self.farm_token.is_some()
    }

    /// The caller a bearer token (if any) names. The farm token is compared in constant time;
    /// API tokens are looked up by their hash, which reveals nothing of a token by its timing.
    pub fn identify(&self, bearer: Option<&str>) -> Result<Caller, Unidentified> {
        if self.is_open() {
            return Ok(Caller::anonymous());
        }
        let given = bearer.ok_or(Unidentified::Missing)?;
        if let Some(t) = &self.farm_token {
            if crate::credentials::token_matches(t, given) {
                return Ok(Caller { name: Some(FARM_TOKEN_NAME.to_string()), role: Role::Admin });
            }
        }
        match self.read().get(&token_hash(given)) {
            Some((name, role)) => Ok(Caller { name: Some(name.clone()), role: *role }),
            None => Err(Unidentified::Wrong),
        }
    }

    /// Admin tokens live now (not counting the farm token).
    pub fn admin_tokens(&self) -> usize {
        self.read().values().filter(|(_, r)| *r == Role::Admin).count()
    }

    /// The role of the live token named `name`.
    pub fn role_of(&self, name: &str) -> Option<Role> {
        self.read().values().find(|(n, _)| n == name).map(|(_, r)| *r)
    }

    /// A token made live (after it is stored).
    pub fn add(&self, hash: [u8; 32], name: String, role: Role) {
        self.write().insert(hash, (name, role));
    }

    /// The token named `name` revoked (after its row is deleted).
    pub fn remove(&self, name: &str) {
        self.write().retain(|_, (n, _)| n != name);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(name: &str, token: &str, role: &str) -> TokenRecord {
        TokenRecord { name: name.into(), role: role.into(), hash: hex::encode(token_hash(token)), created_at: 0.0, created_by: None }
    }

    #[test]
    fn a_farm_without_tokens_is_open_and_one_with_tokens_knows_each_by_name() {
        let open = Access::new(None, vec![]);
        assert!(open.is_open());
        assert_eq!(open.identify(None), Ok(Caller::anonymous()));
        let a = Access::new(Some("farm".into()), vec![record("ann", "t-ann", "submitter"), record("bad", "t-bad", "root")]);
        assert!(!a.is_open());
        assert_eq!(a.identify(None), Err(Unidentified::Missing));
        assert_eq!(a.identify(Some("nope")), Err(Unidentified::Wrong));
        assert_eq!(a.identify(Some("t-bad")), Err(Unidentified::Wrong), "an unknown role never matches");
        assert_eq!(a.identify(Some("farm")).unwrap(), Caller { name: Some("admin".into()), role: Role::Admin });
        let ann = a.identify(Some("t-ann")).unwrap();
        assert_eq!(ann, Caller { name: Some("ann".into()), role: Role::Submitter });
        a.remove("ann");
        assert_eq!(a.identify(Some("t-ann")), Err(Unidentified::Wrong));
        // Tokens alone (no --token) close the farm too.
        assert!(!Access::new(None, vec![record("v", "t-v", "viewer")]).is_open());
    }

    #[test]
    fn owners_manage_their_jobs_admins_every_job_viewers_none() {
        let c = |name: &str, role| Caller { name: Some(name.into()), role };
        assert!(c("ann", Role::Submitter).may_manage(Some("ann")));
        assert!(!c("ann", Role::Submitter).may_manage(Some("bob")));
        assert!(!c("ann", Role::Submitter).may_manage(None));
        assert!(!c("ann", Role::Viewer).may_manage(Some("ann")));
        assert!(c("root", Role::Admin).may_manage(Some("bob")) && c("root", Role::Admin).may_manage(None));
        assert!(Caller::anonymous().may_manage(None));
    }

    #[test]
    fn tokens_are_fresh_and_names_checked() {
        let (a, b) = (new_token().unwrap(), new_token().unwrap());
        assert!(a.starts_with("hft_") && a.len() == 44 && a != b, "{a} {b}");
        assert!(check_name("render-team_1.x").is_ok());
        for bad in ["", "admin", "a b", "ä", "..", "-x", &"x".repeat(65)] {
            assert!(check_name(bad).is_err(), "{bad:?}");
        }
    }
}
