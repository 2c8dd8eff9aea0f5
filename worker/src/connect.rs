//! How a worker reaches the coordinator: its [`WorkerConfig`], the bearer [`Auth`] on every call,
//! the [`ServiceError`]s of a session, and the gRPC [`Endpoint`] from the configured URL, with
//! TLS for an `https://` one (the public web roots, or only the private CA of `--tls-ca`, and a
//! client certificate for mutual TLS), and connection errors spelled out to their cause.

use sha2::{Digest, Sha256};
use std::time::Duration;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity};

#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// `http://HOST:PORT` of the coordinator's gRPC listener.
    pub coordinator: String,
    /// Tiles rendered at once.
    pub slots: u32,
    pub token: Option<String>,
    /// Stable for this process, so a reconnect is recognised as the same worker.
    pub worker_id: String,
    pub hostname: String,
    /// For an `https://` coordinator: the CA to trust and the certificate to show.
    pub tls: Option<ClientTls>,
    /// What this node offers (`--tag`, [`crate::tags`]): jobs that `requires` tags go only to
    /// workers holding all of them.
    pub tags: Vec<String>,
}

impl WorkerConfig {
    /// A config with a fresh worker id and one slot per core.
    pub fn new(coordinator: impl Into<String>) -> Self {
        let hostname = std::env::var("HOSTNAME")
            .ok()
            .or_else(|| std::fs::read_to_string("/etc/hostname").ok().map(|s| s.trim().to_string()))
            .unwrap_or_else(|| "unknown".into());
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        let digest = Sha256::digest(format!("{hostname}/{}/{nanos}", std::process::id()));
        Self {
            coordinator: coordinator.into(),
            slots: std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1),
            token: None,
            worker_id: format!("{hostname}-{}", &hex::encode(digest)[..8]),
            hostname,
            tls: None,
            tags: Vec::new(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid coordinator address {0:?}: {1}")]
    Address(String, String),
    #[error("the token cannot be sent as gRPC metadata (it must be printable ASCII)")]
    Token,
    #[error("cannot connect to the coordinator: {}", chain(.0))]
    Connect(#[from] tonic::transport::Error),
    #[error("the coordinator refused the session: {0}")]
    Status(#[from] tonic::Status),
}

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Clone, Debug)]
pub struct Auth(Option<MetadataValue<Ascii>>);

impl Auth {
    pub fn new(token: Option<&str>) -> Result<Self, ServiceError> {
        match token {
            None => Ok(Auth(None)),
            Some(t) => format!("Bearer {t}").parse().map(|v| Auth(Some(v))).map_err(|_| ServiceError::Token),
        }
    }
}

impl Interceptor for Auth {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// What a worker trusts and shows when the coordinator's URL is `https://`, as PEM bytes.
#[derive(Clone, Debug, Default)]
pub struct ClientTls {
    /// The CA that signed the coordinator's certificate (default: the public web roots).
    pub ca: Option<Vec<u8>>,
    /// This worker's certificate chain and key, for a coordinator that wants one.
    pub identity: Option<(Vec<u8>, Vec<u8>)>,
}

/// The endpoint of `cfg.coordinator`, with TLS when its scheme is `https`.
pub fn endpoint(cfg: &WorkerConfig) -> Result<Endpoint, ServiceError> {
    let url = &cfg.coordinator;
    let bad = |why: String| ServiceError::Address(url.clone(), why);
    let mut endpoint = Endpoint::from_shared(url.clone())
        .map_err(|e| bad(e.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(Duration::from_secs(10))
        .keep_alive_timeout(Duration::from_secs(20));
    let https = url.starts_with("https://");
    match (&cfg.tls, https) {
        (Some(_), false) => return Err(bad("a CA or client certificate was given (--tls-*), so the URL must be https://".into())),
        (tls, true) => {
            let tls = tls.clone().unwrap_or_default();
            let mut c = ClientTlsConfig::new();
            c = match &tls.ca {
                Some(ca) => c.ca_certificate(Certificate::from_pem(ca)),
                None => c.with_webpki_roots(),
            };
            if let Some((cert, key)) = &tls.identity {
                c = c.identity(Identity::from_pem(cert, key));
            }
            endpoint = endpoint.tls_config(c).map_err(|e| bad(chain(&e)))?;
        }
        (None, false) => {}
    }
    Ok(endpoint)
}

/// What is wrong, and what to run instead, when a coordinator's certificate is a CA's
/// (basicConstraints CA:TRUE, as the `openssl req -x509 … -subj /CN=…` one-liner makes): TLS
/// clients refuse a CA certificate as a server's own (webpki's `CaUsedAsEndEntity`), however
/// it is trusted. `serve` refuses such a `--tls-cert` with it; the worker and `hemifarm
/// submit`/`status` add it to that error.
pub const CA_AS_SERVER_CERT: &str = "the coordinator's certificate is a CA certificate (basicConstraints CA:TRUE, as `openssl req -x509` makes), and TLS clients refuse a CA certificate as a server's own, whatever --tls-ca says: make a CA and a coordinator certificate signed by it with `hemifarm certs --out DIR --host NAME`, serve with `--tls-cert DIR/coordinator.pem --tls-key DIR/coordinator.key`, and give workers and clients `--tls-ca DIR/ca.pem`";

/// An error with its causes ("transport error" alone says nothing), and a hint when the
/// cause is the coordinator's certificate.
pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut parts: Vec<String> = vec![e.to_string()];
    let mut cur = e.source();
    while let Some(s) = cur {
        let t = s.to_string();
        if !parts.iter().any(|p| p.contains(&t)) {
            parts.push(t);
        }
        cur = s.source();
    }
    let mut text = parts.join(": ");
    if text.contains("CaUsedAsEndEntity") {
        text.push_str(&format!(" ({CA_AS_SERVER_CERT})"));
    } else if text.contains("UnknownIssuer") || text.contains("invalid peer certificate") {
        text.push_str(" (the coordinator's certificate is not signed by a CA this worker trusts: pass that CA with --tls-ca)");
    } else if text.contains("CertificateRequired") || text.contains("certificate required") {
        text.push_str(" (the coordinator wants a client certificate: pass --tls-cert and --tls-key)");
    }
    text
}
