//! `hemifarm status [ID]`: a farm's jobs as a table, or one job's full status.

use crate::cli::client::Client;
use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct StatusCmd {
    /// One job's id (default: list every job).
    pub id: Option<String>,
    #[arg(long, env = "HEMIFARM_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// PEM CA that signed an https:// farm's certificate (default: the public web roots).
    #[arg(long, env = "HEMIFARM_TLS_CA")]
    pub tls_ca: Option<std::path::PathBuf>,
}

pub fn run(cmd: StatusCmd) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async move {
        let client = Client::with_tls(&cmd.server, cmd.token.clone(), cmd.tls_ca.as_deref())?;
        if let Some(id) = &cmd.id {
            let job = client.job(id).await?;
            println!("{}", serde_json::to_string_pretty(&job)?);
            return Ok(());
        }
        let jobs = client.jobs().await?;
        if cmd.json {
            println!("{}", serde_json::to_string_pretty(&jobs)?);
            return Ok(());
        }
        println!("{:<16}  {:<8}  {:>6}  {:>13}  {:>4}  {:>9}  error", "id", "state", "done", "tiles", "prio", "elapsed");
        for j in &jobs.jobs {
            println!(
                "{:<16}  {:<8}  {:>5.1}%  {:>6}/{:<6}  {:>4}  {:>8.1}s  {}",
                j.id,
                j.state.name(),
                j.progress * 100.0,
                j.tiles.done,
                j.tiles.total,
                j.priority,
                j.elapsed.unwrap_or(0.0),
                j.error.as_deref().unwrap_or("")
            );
        }
        Ok(())
    })
}
