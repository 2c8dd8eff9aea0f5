//! `hemifarm-worker`: a render node. It dials the coordinator, renders the tiles it is
//! assigned and streams them back; start as many as you have machines.
//!
//! # Layout
//! - this file: flags, logging, the runtime;
//! - [`hemifarm_worker::service`]: the session, reconnects, scene cache and tile execution.
//!
//! Not for: one-off local renders (`hemifarm render`) or running the farm itself
//! (`hemifarm serve`).

use anyhow::{Context, Result, bail};
use clap::Parser;
use hemifarm_worker::connect::ClientTls;
use hemifarm_worker::logging::LogFormat;
use hemifarm_worker::service::{WorkerConfig, run};
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(name = "hemifarm-worker", version, about = "A hemifarm render node")]
struct Args {
    /// The coordinator's gRPC URL (`hemifarm serve --grpc-listen`): http://HOST:PORT, or
    /// https://HOST:PORT when it serves TLS.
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
    /// PEM CA that signed the coordinator's certificate (for an https:// coordinator; default:
    /// the public web roots).
    #[arg(long, env = "HEMIFARM_TLS_CA")]
    tls_ca: Option<PathBuf>,
    /// PEM certificate this worker shows a coordinator that asks for one (mutual TLS).
    #[arg(long, env = "HEMIFARM_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// The PEM private key of --tls-cert.
    #[arg(long, env = "HEMIFARM_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// A tag this node offers, e.g. `gpu` (repeatable): a job whose `requires` lists tags runs
    /// only on workers holding all of them.
    #[arg(long = "tag", value_name = "NAME")]
    tags: Vec<String>,
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read the {what} {}", path.display()))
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
    hemifarm_worker::tags::check(&args.tags).map_err(|e| anyhow::anyhow!("--tag: {e}"))?;
    cfg.tags = args.tags;
    if args.tls_ca.is_some() || args.tls_cert.is_some() {
        let ca = args.tls_ca.as_deref().map(|p| read(p, "CA certificate (--tls-ca)")).transpose()?;
        let identity = match (&args.tls_cert, &args.tls_key) {
            (Some(c), Some(k)) => Some((read(c, "certificate (--tls-cert)")?, read(k, "key (--tls-key)")?)),
            _ => None,
        };
        cfg.tls = Some(ClientTls { ca, identity });
    }
    // A bad URL or TLS setting is reported now, not as a retry loop.
    hemifarm_worker::connect::endpoint(&cfg)?;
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
