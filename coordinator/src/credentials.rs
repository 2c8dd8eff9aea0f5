//! Who may do what: the API token and the worker credentials, kept apart.
//!
//! - The API token (`serve --token`) opens the HTTP API.
//! - Worker credentials (`serve --worker-token`, one per host or pool) open the gRPC worker
//!   endpoint and nothing else: the HTTP API refuses them, and with any worker credential
//!   configured the API token cannot lease tiles.
//! - A one-token setup (no `--worker-token`) keeps working: the API token then also admits
//!   workers, as one *shared* credential; the farm cannot tell those workers apart by
//!   anything they cannot forge, so it tells them apart by their self-declared ids (and says so
//!   in `serve --help`). Under mutual TLS a worker's client certificate is its identity.
//! - The embedded worker gets a credential of its own ([`Credentials::add_local`]), random per
//!   process, so it is never mistaken for a remote worker.
//!
//! A worker's identity ([`Credential::id`]) is what the failure policy, the bars and the
//! per-credential caps count. It is derived from the secret (a short sha256 fingerprint), never
//! from anything in the worker's hello.
//!
//! This module is a leaf (the HTTP side and the gRPC side both import it), which is why the
//! constant-time comparison lives here.

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// Whether `given` is `expected`, in constant time (`subtle`), so response timing reveals
/// neither a prefix nor the length: both sides are hashed to 32 bytes first, since a slice
/// comparison of unequal lengths returns early.
pub fn token_matches(expected: &str, given: &str) -> bool {
    let (a, b) = (Sha256::digest(expected.as_bytes()), Sha256::digest(given.as_bytes()));
    a.as_slice().ct_eq(b.as_slice()).into()
}

/// The token of an `Authorization: Bearer <token>` header value.
pub fn bearer(header: Option<&str>) -> Option<&str> {
    header.and_then(|v| v.strip_prefix("Bearer "))
}

/// A worker's identity as the farm sees it.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Credential {
    /// `cred-<8 hex>` (a worker token's fingerprint), `cert-<8 hex>` (a client certificate's),
    /// `local` (the embedded worker), `shared` (the API token in a one-token setup) or `open`
    /// (a farm without any token).
    pub id: String,
    /// Held by many workers (the one-token setup or an open farm): the failure policy then
    /// counts the self-declared worker id under it too.
    pub shared: bool,
}

impl Credential {
    /// A credential of the process itself (benchmarks and unit tests drive the scheduler
    /// directly), one per name.
    pub fn in_process(name: &str) -> Credential {
        Credential { id: format!("in-process-{name}"), shared: false }
    }
    /// The process's own workers (the embedded worker, benchmarks' and tests' in-process
    /// ones): exempt from slow start (`scheduler::trust`), as nothing remote holds them.
    pub fn is_own(&self) -> bool {
        self.id == "local" || self.id.starts_with("in-process-")
    }
    /// The key the failure policy, bars and caps count under for a worker that calls itself
    /// `worker_id`: the credential, plus the self-declared id when the credential is shared.
    pub fn key(&self, worker_id: &str) -> String {
        if self.shared { format!("{}/{}", self.id, crate::logsafe::Short(worker_id)) } else { self.id.clone() }
    }
}

/// Why a worker was not let in.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    #[error("a valid worker credential is required")]
    Missing,
    #[error("that is the API token; this farm has worker credentials (--worker-token) and only they may lease tiles")]
    ApiToken,
}

/// The farm's secrets.
#[derive(Clone, Debug, Default)]
pub struct Credentials {
    api: Option<String>,
    /// (id, secret) of every worker credential, the embedded worker's included.
    workers: Vec<(String, String)>,
    /// Whether any came from `--worker-token` (then the API token admits no worker).
    separate: bool,
}

fn fingerprint(prefix: &str, bytes: &[u8]) -> String {
    format!("{prefix}-{}", &hex::encode(Sha256::digest(bytes))[..8])
}

impl Credentials {
    /// The API token and the `--worker-token`s (empty ones ignored).
    pub fn new(api: Option<String>, worker_tokens: &[String]) -> Credentials {
        let workers: Vec<(String, String)> =
            worker_tokens.iter().filter(|t| !t.is_empty()).map(|t| (fingerprint("cred", t.as_bytes()), t.clone())).collect();
        Credentials { api: api.filter(|t| !t.is_empty()), separate: !workers.is_empty(), workers }
    }

    /// The API token, if the farm has one.
    pub fn api(&self) -> Option<&str> {
        self.api.as_deref()
    }

    /// A fresh random credential for the embedded worker (128 bits from the OS), admitted as
    /// `local`; returns its secret.
    pub fn add_local(&mut self) -> String {
        let mut b = [0u8; 16];
        getrandom::fill(&mut b).expect("the OS random source failed");
        let secret = format!("local-{}", hex::encode(b));
        self.workers.push(("local".into(), secret.clone()));
        secret
    }

    /// The worker presenting `given` (its bearer token, if any) and, under mutual TLS, the DER
    /// of its client certificate.
    pub fn worker(&self, given: Option<&str>, cert: Option<&[u8]>) -> Result<Credential, Refused> {
        if let Some(g) = given {
            // Every secret is compared (no early exit), so timing says nothing of which matched.
            let mut found = None;
            for (id, secret) in &self.workers {
                if token_matches(secret, g) && found.is_none() {
                    found = Some(id.clone());
                }
            }
            if let Some(id) = found {
                return Ok(self.with_cert(Credential { id, shared: false }, cert));
            }
            if let Some(api) = &self.api {
                if token_matches(api, g) {
                    if self.separate {
                        return Err(Refused::ApiToken);
                    }
                    return Ok(self.with_cert(Credential { id: "shared".into(), shared: true }, cert));
                }
            }
        }
        if self.api.is_none() && !self.separate {
            return Ok(self.with_cert(Credential { id: "open".into(), shared: true }, cert));
        }
        Err(Refused::Missing)
    }

    /// Under mutual TLS the certificate is the identity (each host has its own), unless the
    /// secret already names the embedded worker.
    fn with_cert(&self, c: Credential, cert: Option<&[u8]>) -> Credential {
        match cert {
            Some(der) if c.id != "local" => Credential { id: fingerprint("cert", der), shared: false },
            _ => c,
        }
    }

    /// Whether `given` is a worker credential (which the HTTP API refuses).
    pub fn is_worker_secret(&self, given: &str) -> bool {
        self.workers.iter().fold(false, |any, (_, s)| token_matches(s, given) | any)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_exact_token_matches() {
        assert!(token_matches("s3cret", "s3cret"));
        for wrong in ["", "s3cre", "s3cret ", "S3cret", "s3cret\0", "x"] {
            assert!(!token_matches("s3cret", wrong), "{wrong:?}");
        }
        assert_eq!(bearer(Some("Bearer abc")), Some("abc"));
        assert_eq!(bearer(Some("Basic abc")), None);
        assert_eq!(bearer(None), None);
    }

    #[test]
    fn worker_credentials_and_the_api_token_are_apart() {
        let mut c = Credentials::new(Some("api".into()), &["w1".into(), "w2".into()]);
        let local = c.add_local();
        let w1 = c.worker(Some("w1"), None).unwrap();
        let w2 = c.worker(Some("w2"), None).unwrap();
        assert!(w1.id.starts_with("cred-") && w1.id != w2.id && !w1.shared);
        assert_eq!(c.worker(Some(&local), None).unwrap().id, "local");
        assert_eq!(c.worker(Some("api"), None), Err(Refused::ApiToken));
        assert_eq!(c.worker(Some("nope"), None), Err(Refused::Missing));
        assert_eq!(c.worker(None, None), Err(Refused::Missing));
        assert!(c.is_worker_secret("w2") && c.is_worker_secret(&local) && !c.is_worker_secret("api"));
        // A client certificate is the identity, whichever secret came with it.
        let cert = c.worker(Some("w1"), Some(b"der")).unwrap();
        assert!(cert.id.starts_with("cert-") && cert.id == c.worker(Some("w2"), Some(b"der")).unwrap().id);
    }

    #[test]
    fn a_one_token_farm_admits_workers_with_the_api_token_as_one_shared_credential() {
        let c = Credentials::new(Some("api".into()), &[]);
        let s = c.worker(Some("api"), None).unwrap();
        assert!(s.shared);
        assert_ne!(s.key("a"), s.key("b"), "shared: the self-declared id is counted under it");
        assert_eq!(c.worker(Some("x"), None), Err(Refused::Missing));
        let open = Credentials::new(None, &[]);
        assert!(open.worker(None, None).unwrap().shared);
        let separate = Credentials::new(None, &["w".into()]);
        assert_eq!(separate.worker(None, None), Err(Refused::Missing));
        assert_eq!(separate.worker(Some("w"), None).unwrap().key("a"), separate.worker(Some("w"), None).unwrap().key("b"));
    }
}
