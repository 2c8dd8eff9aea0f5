//! `hemifarm serve`: the coordinator — HTTP API, gRPC endpoint for workers, lease sweeper and,
//! by default, in-process workers on every core (the embedded farm: nothing else to start).

use crate::farm::{Farm, Limits};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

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
    /// Shared secret for the API (Bearer) and for workers.
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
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
}

pub fn run(cmd: ServeCmd) -> Result<()> {
    hemifarm_worker::logging::init(cmd.log_format);
    if !(cmd.lease_timeout > 0.0 && cmd.lease_timeout <= 86_400.0) {
        bail!("--lease-timeout {} must be within (0, 86400] seconds", cmd.lease_timeout);
    }
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(serve(cmd))
}

async fn serve(cmd: ServeCmd) -> Result<()> {
    let limits = Limits {
        max_upload_bytes: cmd.max_upload_mb.saturating_mul(1024 * 1024),
        max_pixels: cmd.max_pixels,
        max_spp: cmd.max_spp,
        ..Limits::default()
    };
    let token = cmd.token.clone().filter(|t| !t.is_empty());
    let lease_timeout = Duration::from_secs_f64(cmd.lease_timeout);
    let data_dir = cmd.data_dir.clone();
    let farm = tokio::task::spawn_blocking(move || Farm::open(&data_dir, lease_timeout, limits, token))
        .await?
        .with_context(|| format!("cannot open the data dir {}", cmd.data_dir.display()))?;

    let grpc = tokio::net::TcpListener::bind(cmd.grpc_listen)
        .await
        .with_context(|| format!("cannot listen for workers on {}", cmd.grpc_listen))?;
    let grpc_addr = grpc.local_addr()?;
    let http = tokio::net::TcpListener::bind(cmd.listen).await.with_context(|| format!("cannot listen for HTTP on {}", cmd.listen))?;
    let http_addr = http.local_addr()?;

    let service = crate::grpc::service(farm.clone());
    tokio::spawn(async move {
        let r = tonic::transport::Server::builder()
            .tcp_nodelay(true)
            .add_service(service)
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(grpc))
            .await;
        if let Err(e) = r {
            tracing::error!("gRPC server stopped: {e}");
        }
    });
    let app = crate::http::router(farm.clone());
    tokio::spawn(async move {
        if let Err(e) = axum::serve(http, app).await {
            tracing::error!("HTTP server stopped: {e}");
        }
    });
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
        // The embedded worker speaks the same protocol as a remote one, over loopback, so
        // there is one tile path.
        let mut ip = grpc_addr.ip();
        if ip.is_unspecified() {
            ip = if ip.is_ipv4() { std::net::Ipv4Addr::LOCALHOST.into() } else { std::net::Ipv6Addr::LOCALHOST.into() };
        }
        let mut cfg = hemifarm_worker::service::WorkerConfig::new(format!("http://{}", SocketAddr::new(ip, grpc_addr.port())));
        cfg.slots = slots.min(1024);
        cfg.token = farm.token.clone();
        cfg.worker_id = format!("local-{}", cfg.hostname);
        tokio::spawn(async move {
            if let Err(e) = hemifarm_worker::service::run(cfg).await {
                tracing::error!("the local worker stopped: {e}");
            }
        });
    }
    eprintln!(
        "hemifarm: API on http://{http_addr}, workers dial http://{grpc_addr}, data in {}, {slots} local worker slot(s){}",
        cmd.data_dir.display(),
        if farm.token.is_some() { ", token required" } else { "" }
    );
    shutdown_signal().await;
    // Whatever was acknowledged is already durable; this only lets queued history land.
    let _ = tokio::time::timeout(Duration::from_secs(5), farm.store.barrier()).await;
    eprintln!("hemifarm: stopped");
    let _: Arc<Farm> = farm;
    Ok(())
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
