//! `hemifarm-worker`: a render node. It dials the coordinator, renders the tiles it is
//! assigned and streams them back; start as many as you have machines.
//!
//! # Layout
//! - this file: flags, logging, the runtime;
//! - [`hemifarm_worker::service`]: the session, reconnects, scene cache and tile execution.
//!
//! Not for: one-off local renders (`hemifarm render`) or running the farm itself
//! (`hemifarm serve`).

use anyhow::{Result, bail};
use clap::Parser;
use hemifarm_worker::logging::LogFormat;
use hemifarm_worker::service::{WorkerConfig, run};

#[derive(Parser, Debug)]
#[command(name = "hemifarm-worker", version, about = "A hemifarm render node")]
struct Args {
    /// The coordinator's gRPC address (`hemifarm serve --grpc-listen`).
    #[arg(long, env = "HEMIFARM_COORDINATOR")]
    coordinator: String,
    /// Tiles rendered at once (default: one per core).
    #[arg(long, env = "HEMIFARM_SLOTS")]
    slots: Option<u32>,
    /// The farm's shared token, if the coordinator was started with one.
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Worker id shown in `GET /v1/workers` (default: hostname plus a random suffix).
    #[arg(long)]
    id: Option<String>,
    /// Log lines as text or as JSON objects (with job, tile, attempt and worker fields).
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Serve `/healthz` and `/readyz` (coordinator reachable) here, for probes.
    #[arg(long)]
    health_listen: Option<std::net::SocketAddr>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    hemifarm_worker::logging::init(args.log_format);
    let mut cfg = WorkerConfig::new(args.coordinator);
    if let Some(s) = args.slots {
        if s == 0 || s > 1024 {
            bail!("--slots {s} must be within 1..=1024");
        }
        cfg.slots = s;
    }
    cfg.token = args.token.filter(|t| !t.is_empty());
    if let Some(id) = args.id {
        cfg.worker_id = id;
    }
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let (health_listen, coordinator) = (args.health_listen, cfg.coordinator.clone());
    rt.block_on(async move {
        if let Some(addr) = health_listen {
            let l = tokio::net::TcpListener::bind(addr).await.map_err(|e| anyhow::anyhow!("cannot listen for probes on {addr}: {e}"))?;
            tokio::spawn(hemifarm_worker::health::serve(l, coordinator));
        }
        tokio::select! {
            r = run(cfg) => r.map_err(anyhow::Error::from),
            _ = tokio::signal::ctrl_c() => Ok(()),
        }
    })
}
