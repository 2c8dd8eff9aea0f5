//! The farm benchmarks' processes: the release binaries beside this one, free loopback ports,
//! waiting for a coordinator to answer, and a child killed when dropped.

use anyhow::{Result, bail};
use hemifarm_coordinator::cli::client::Client;
use std::path::PathBuf;
use std::process::Child;
use std::time::Duration;

pub fn sibling_binary(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.with_file_name(name);
    if !p.exists() {
        bail!("{} not found next to {} (cargo build --release --workspace)", name, exe.display());
    }
    Ok(p)
}

pub fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Polls `/healthz` until the coordinator answers (10 s at most).
pub async fn wait_until_healthy(client: &Client) -> Result<()> {
    for _ in 0..200 {
        if client.get("/healthz").await.is_ok() {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    bail!("the coordinator did not start")
}

pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
