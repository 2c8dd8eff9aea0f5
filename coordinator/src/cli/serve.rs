//! `hemifarm serve`: the coordinator — HTTP API, gRPC endpoint for workers, lease sweeper and,
//! by default, in-process workers on every core (the embedded farm: nothing else to start).
//!
//! With `--tls-cert/--tls-key` both ports speak TLS only ([`crate::tls`]); `--tls-client-ca`
//! also makes workers show a certificate that CA signed. The embedded worker reaches the
//! coordinator through no port at all: over the in-process channel ([`crate::inproc`]: the
//! same messages and session code as gRPC, never encoded), with a random credential of its own
//! (`crate::credentials`) checked as a remote worker's token is.

use crate::credentials::Credentials;
use crate::farm::{Farm, Limits};
use crate::scheduler::TrustLimits;
use crate::tls::{self, Port};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio_rustls::TlsAcceptor;

#[derive(Args, Debug)]
pub struct ServeCmd {
    /// HTTP API address.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// gRPC address workers dial.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub grpc_listen: SocketAddr,
    /// Where jobs, scenes, tiles and results live (created if missing).
    #[arg(long, default_value = "hemifarm-data")]
    pub data_dir: PathBuf,
    /// Tile slots of the in-process worker (default: all cores; 0: a pure coordinator).
    #[arg(long)]
    pub local_workers: Option<u32>,
    /// Secret for the HTTP API (Bearer). Without --worker-token it also admits workers: a
    /// one-token setup, which keeps working, but then every worker shares one identity (the
    /// failure policy tells them apart only by the ids they declare) and a worker holds a key
    /// to the whole API. Give workers their own --worker-token.
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// A worker credential (repeat it, or comma-separate in the env, one per host or pool):
    /// it admits workers (`hemifarm-worker --token`) and is refused by the HTTP API; with any
    /// given, --token no longer admits workers. Failures, bars and the per-credential caps
    /// count credentials (under --tls-client-ca, client certificates), not worker ids.
    #[arg(long, env = "HEMIFARM_WORKER_TOKENS", hide_env_values = true, value_delimiter = ',')]
    pub worker_token: Vec<String>,
    /// Worker sessions one credential may hold open at once (more are refused).
    #[arg(long, default_value_t = crate::scheduler::DEFAULT_MAX_SESSIONS_PER_CREDENTIAL)]
    pub max_sessions_per_credential: u32,
    /// Tile slots one credential's sessions may declare in all (more are refused).
    #[arg(long, default_value_t = crate::scheduler::DEFAULT_MAX_SLOTS_PER_CREDENTIAL)]
    pub max_slots_per_credential: u32,
    /// The shortest maximum lease, seconds: a lease ends after the longer of this and 8 times
    /// the job's slowest measured tile, heartbeats or not (the tile goes to another worker).
    #[arg(long, default_value_t = crate::scheduler::DEFAULT_MAX_LEASE_SECS)]
    pub max_lease_secs: f64,
    /// The fraction (0 to 1) of tiles rendered a second time by a worker of another credential
    /// and compared bit for bit before they are stored: on a mismatch a third render decides and
    /// the credential it contradicts is blocklisted. Costs that fraction of extra renders; a
    /// chosen tile waits while only one credential is connected.
    #[arg(long, default_value_t = 0.0)]
    pub verify_fraction: f64,
    /// MiB of worker messages (tile results) the coordinator holds at once, over every worker:
    /// a worker whose result does not fit waits (its stream is not read) until one is handled.
    #[arg(long, default_value_t = crate::inflight::DEFAULT_BUDGET_MB)]
    pub result_budget_mb: usize,
    /// Seconds a lease may go without progress before its tile is given to another worker.
    #[arg(long, default_value_t = 30.0)]
    pub lease_timeout: f64,
    /// Largest accepted scene upload, MiB (413 above it).
    #[arg(long, default_value_t = crate::limits::DEFAULT_MAX_UPLOAD_MB)]
    pub max_upload_mb: usize,
    /// Largest accepted frame, pixels (422 above it).
    #[arg(long, default_value_t = crate::limits::DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// Largest accepted samples per pixel (422 above it).
    #[arg(long, default_value_t = crate::limits::DEFAULT_MAX_SPP)]
    pub max_spp: u32,
    /// Log lines as text or as JSON objects (with job, tile, attempt and worker fields).
    #[arg(long, value_enum, default_value_t = hemifarm_worker::logging::LogFormat::Text)]
    pub log_format: hemifarm_worker::logging::LogFormat,
    /// Serve HTTPS and gRPC over TLS with this PEM certificate chain (the leaf first).
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The PEM private key of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS for workers: they must present a certificate signed by this PEM CA.
    #[arg(long, requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// Seconds a request body may stall before it is cut (408).
    #[arg(long, default_value_t = crate::limits::DEFAULT_BODY_TIMEOUT_SECS)]
    pub body_timeout: f64,
    /// Uploads (POST /v1/jobs) one client IP may have in flight (0: no limit; 429 above it).
    #[arg(long, default_value_t = crate::limits::DEFAULT_UPLOADS_PER_CLIENT)]
    pub uploads_per_client: u32,
    /// Uploads one client IP may start per minute, sustained (0: no limit; 429 above it).
    #[arg(long, default_value_t = crate::limits::DEFAULT_UPLOAD_RATE)]
    pub upload_rate: u32,
    /// Uploads one client IP may start at once above --upload-rate.
    #[arg(long, default_value_t = crate::limits::DEFAULT_UPLOAD_BURST)]
    pub upload_burst: u32,
    /// Neighbouring frames a worker is handed the same tile region of, one after another, on a
    /// job of several frames (1: it keeps to one frame; docs/FARM_BENCHMARKS.md §3). At most
    /// the frames a worker keeps loaded.
    #[arg(long, default_value_t = crate::scheduler::DEFAULT_FRAME_CHUNK)]
    pub frame_chunk: u32,
    /// A farm-wide webhook (repeat it): every job's state changes are POSTed to this URL,
    /// besides each job's own `notify_url` (docs/deploy.md, "Webhooks").
    #[arg(long = "webhook", value_name = "URL")]
    pub webhook: Vec<String>,
    /// The key webhook bodies are signed with (HMAC-SHA256 in `X-Hemifarm-Signature-256:
    /// sha256=<hex>`, as GitHub signs); without one, bodies go unsigned.
    #[arg(long, env = "HEMIFARM_WEBHOOK_SECRET", hide_env_values = true, conflicts_with = "webhook_secret_file")]
    pub webhook_secret: Option<String>,
    /// --webhook-secret read from this file (surrounding whitespace dropped).
    #[arg(long, value_name = "PATH")]
    pub webhook_secret_file: Option<PathBuf>,
    /// Let webhooks go to loopback, private and link-local addresses (refused by default, so a
    /// submitter cannot make the coordinator POST into its own network).
    #[arg(long)]
    pub webhook_allow_private: bool,
    /// An owner's weight within a priority, OWNER=WEIGHT (repeatable; OWNER is an API token's
    /// name, see `hemifarm token`): a freed slot goes to the owner with the fewest running tiles
    /// per unit of weight. Owners not named weigh 1.
    #[arg(long = "share", value_name = "OWNER=WEIGHT")]
    pub share: Vec<String>,
    /// Delete finished jobs (done, failed, canceled), with their files, this many days after
    /// they finished (checked at start and hourly; default: keep them until deleted).
    #[arg(long)]
    pub keep_days: Option<f64>,
}

/// The webhook settings of `cmd`, every `--webhook` checked (resolved) now.
async fn webhook_config(cmd: &ServeCmd) -> Result<crate::webhooks::Config> {
    let secret = match (&cmd.webhook_secret, &cmd.webhook_secret_file) {
        (Some(s), _) => Some(s.clone()),
        (None, Some(path)) => Some(
            std::fs::read_to_string(path)
                .with_context(|| format!("cannot read --webhook-secret-file {}", path.display()))?
                .trim()
                .to_string(),
        ),
        (None, None) => None,
    };
    if secret.as_ref().is_some_and(|s| s.is_empty()) {
        bail!("the webhook secret is empty: give --webhook-secret a value, or a --webhook-secret-file that holds one");
    }
    let mut urls = Vec::new();
    for u in &cmd.webhook {
        urls.push(crate::webhooks::check_url(u, cmd.webhook_allow_private).await.map_err(|e| anyhow::anyhow!("--webhook: {e}"))?);
    }
    Ok(crate::webhooks::Config { urls, secret: secret.map(String::into_bytes), allow_private: cmd.webhook_allow_private })
}

pub fn run(cmd: ServeCmd) -> Result<()> {
    hemifarm_worker::logging::init(cmd.log_format);
    if !(cmd.lease_timeout > 0.0 && cmd.lease_timeout <= 86_400.0) {
        bail!("--lease-timeout {} must be within (0, 86400] seconds", cmd.lease_timeout);
    }
    if !(cmd.body_timeout > 0.0 && cmd.body_timeout <= 3600.0) {
        bail!("--body-timeout {} must be within (0, 3600] seconds", cmd.body_timeout);
    }
    if !(cmd.max_lease_secs > 0.0 && cmd.max_lease_secs <= 7.0 * 86_400.0) {
        bail!("--max-lease-secs {} must be within (0, 604800] seconds", cmd.max_lease_secs);
    }
    if cmd.result_budget_mb == 0 || cmd.result_budget_mb > 1 << 20 {
        bail!("--result-budget-mb {} must be within 1..=1048576", cmd.result_budget_mb);
    }
    if !(0.0..=1.0).contains(&cmd.verify_fraction) {
        bail!("--verify-fraction {} must be within 0..=1", cmd.verify_fraction);
    }
    if cmd.max_sessions_per_credential == 0 || cmd.max_slots_per_credential == 0 {
        bail!("--max-sessions-per-credential and --max-slots-per-credential must be at least 1");
    }
    if !(1..=crate::scheduler::MAX_FRAME_CHUNK).contains(&cmd.frame_chunk) {
        bail!(
            "--frame-chunk {} must be within 1..={} (the frames a worker keeps loaded)",
            cmd.frame_chunk,
            crate::scheduler::MAX_FRAME_CHUNK
        );
    }
    if cmd.keep_days.is_some_and(|d| !(d > 0.0 && d <= 36_500.0)) {
        bail!("--keep-days {} must be within (0, 36500] days", cmd.keep_days.unwrap_or_default());
    }
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(serve(cmd))
}

async fn serve(cmd: ServeCmd) -> Result<()> {
    let shares = crate::scheduler::Shares::parse(&cmd.share).map_err(anyhow::Error::msg)?;
    let limits = Limits {
        max_upload_bytes: cmd.max_upload_mb.saturating_mul(1024 * 1024),
        max_pixels: cmd.max_pixels,
        max_spp: cmd.max_spp,
        ..Limits::default()
    };
    let hooks = webhook_config(&cmd).await?;
    let mut credentials = Credentials::new(cmd.token.clone(), &cmd.worker_token);
    // The embedded worker's own credential: never the API token, never a remote worker's.
    let local_secret = credentials.add_local();
    let lease_timeout = Duration::from_secs_f64(cmd.lease_timeout);
    let data_dir = cmd.data_dir.clone();
    let farm = tokio::task::spawn_blocking(move || Farm::open_with(&data_dir, lease_timeout, limits, credentials))
        .await?
        .with_context(|| format!("cannot open the data dir {}", cmd.data_dir.display()))?;
    farm.webhooks.start(hooks, farm.sched.clone(), farm.store.subscribe_states())?;
    if cmd.token.is_none() {
        crate::cli::first_token::ensure(&farm, cmd.listen, &cmd.data_dir)?;
    }
    farm.sched.set_frame_chunk(cmd.frame_chunk);
    farm.sched.set_shares(shares);
    if let Some(days) = cmd.keep_days {
        tokio::spawn(crate::retention::keep_days(farm.clone(), days));
    }
    farm.sched.set_trust_limits(TrustLimits {
        max_sessions_per_credential: cmd.max_sessions_per_credential,
        max_slots_per_credential: cmd.max_slots_per_credential,
        max_lease_floor: Duration::from_secs_f64(cmd.max_lease_secs),
        verify_fraction: cmd.verify_fraction,
    });

    let grpc = tokio::net::TcpListener::bind(cmd.grpc_listen)
        .await
        .with_context(|| format!("cannot listen for workers on {}", cmd.grpc_listen))?;
    let grpc_addr = grpc.local_addr()?;
    let http = tokio::net::TcpListener::bind(cmd.listen).await.with_context(|| format!("cannot listen for HTTP on {}", cmd.listen))?;
    let http_addr = http.local_addr()?;

    let tls = match (&cmd.tls_cert, &cmd.tls_key) {
        (Some(cert), Some(key)) => Some((
            tls::server_config(cert, key, None, Port::Http)?,
            tls::server_config(cert, key, cmd.tls_client_ca.as_deref(), Port::Grpc)?,
        )),
        _ => None,
    };
    let scheme = if tls.is_some() { "https" } else { "http" };
    // One result budget for every way in: the public port and the embedded worker's channel.
    let budget = crate::inflight::Budget::new(cmd.result_budget_mb << 20);
    match &tls {
        None => spawn_grpc(farm.clone(), budget.clone(), tokio_stream::wrappers::TcpListenerStream::new(grpc)),
        Some((_, grpc_tls)) => {
            spawn_grpc(farm.clone(), budget.clone(), tls::incoming(grpc, TlsAcceptor::from(grpc_tls.clone()), Port::Grpc))
        }
    }
    let http_limits = crate::http::limits::HttpLimits {
        body_timeout: Duration::from_secs_f64(cmd.body_timeout),
        uploads_per_client: cmd.uploads_per_client,
        upload_rate: cmd.upload_rate,
        upload_burst: cmd.upload_burst,
        ..Default::default()
    };
    let app = crate::http::router_with(farm.clone(), http_limits);
    let http_tls = tls.as_ref().map(|(h, _)| TlsAcceptor::from(h.clone()));
    tokio::spawn(crate::http::server::serve(http, app, http_tls));
    let sweeper = farm.sched.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(crate::lease::sweep_period(lease_timeout));
        loop {
            tick.tick().await;
            sweeper.expire_leases();
        }
    });

    let slots = cmd.local_workers.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1));
    if slots > 0 {
        // The embedded worker speaks the same protocol as a remote one, with the same session
        // code on both ends, so there is one tile path; its messages go over an in-process
        // channel instead of loopback gRPC (docs/FARM_BENCHMARKS.md §6), and the scenes
        // validated here are handed over in memory.
        farm.local_workers.store(true, std::sync::atomic::Ordering::Relaxed);
        let (dialer, calls) = hemifarm_worker::inproc::channel();
        crate::inproc::serve(farm.clone(), budget, calls);
        let mut cfg = hemifarm_worker::service::WorkerConfig::new(crate::inproc::PEER);
        cfg.slots = slots.min(1024);
        cfg.token = Some(local_secret);
        cfg.worker_id = format!("local-{}", cfg.hostname);
        tokio::spawn(async move {
            if let Err(e) = hemifarm_worker::service::run_in_process(cfg, dialer).await {
                tracing::error!("the local worker stopped: {e}");
            }
        });
    }
    eprintln!(
        "hemifarm: API on {scheme}://{http_addr}, workers dial {scheme}://{grpc_addr}, data in {}, {slots} local worker slot(s){}{}",
        cmd.data_dir.display(),
        if farm.access.is_open() { ", open (no token)" } else { ", token required" },
        if cmd.tls_client_ca.is_some() { ", worker certificates required" } else { "" }
    );
    shutdown_signal().await;
    // Whatever was acknowledged is already durable; this only lets queued history land.
    let _ = tokio::time::timeout(Duration::from_secs(5), farm.store.barrier()).await;
    eprintln!("hemifarm: stopped");
    let _: Arc<Farm> = farm;
    Ok(())
}

/// Runs the gRPC service on `incoming` (plain TCP or TLS streams) until the process ends.
fn spawn_grpc<IO, E>(
    farm: Arc<Farm>,
    budget: crate::inflight::Budget,
    incoming: impl futures::Stream<Item = Result<IO, E>> + Send + 'static,
) where
    IO: tokio::io::AsyncRead + tokio::io::AsyncWrite + tonic::transport::server::Connected + Unpin + Send + 'static,
    IO::ConnectInfo: Clone + Send + Sync + 'static,
    E: Into<Box<dyn std::error::Error + Send + Sync>> + Send + 'static,
{
    let service = crate::grpc::service_with(farm, budget);
    tokio::spawn(async move {
        let r = tonic::transport::Server::builder().tcp_nodelay(true).add_service(service).serve_with_incoming(incoming).await;
        if let Err(e) = r {
            tracing::error!("gRPC server stopped: {e}");
        }
    });
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => {
                let _ = ctrl_c.await;
                return;
            }
        };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}
