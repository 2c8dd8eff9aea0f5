//! Control of running work from the command line: `hemifarm pause ID`, `resume ID`,
//! `requeue ID --frame N` (a job's owner or an admin), `drain WORKER` and `undrain WORKER`
//! (an admin). Each prints the job's or the worker's new state.

use crate::cli::client::FarmArgs;
use anyhow::Result;
use clap::Args;
use serde_json::Value;

/// `hemifarm pause|resume ID`.
#[derive(Args, Debug)]
pub struct JobCmd {
    /// The job's id.
    pub id: String,
    #[command(flatten)]
    pub farm: FarmArgs,
}

/// `hemifarm requeue ID --frame N`.
#[derive(Args, Debug)]
pub struct RequeueCmd {
    /// The job's id.
    pub id: String,
    /// The frame to render again (one of the job's frames).
    #[arg(long)]
    pub frame: u32,
    #[command(flatten)]
    pub farm: FarmArgs,
}

/// `hemifarm drain|undrain WORKER`.
#[derive(Args, Debug)]
pub struct WorkerCmd {
    /// The worker's id, as `GET /v1/workers` lists it.
    pub worker: String,
    #[command(flatten)]
    pub farm: FarmArgs,
}

fn post(farm: &FarmArgs, path: &str) -> Result<Value> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async { farm.client()?.call(reqwest::Method::POST, path, None).await })
}

/// Posts `action` on job `id` and prints `ID STATE`.
pub fn job(cmd: JobCmd, action: &str) -> Result<()> {
    let s = post(&cmd.farm, &format!("/v1/jobs/{}/{action}", cmd.id))?;
    println!("{} {}", cmd.id, s["state"].as_str().unwrap_or("?"));
    Ok(())
}

pub fn requeue(cmd: RequeueCmd) -> Result<()> {
    let s = post(&cmd.farm, &format!("/v1/jobs/{}/frames/{}/requeue", cmd.id, cmd.frame))?;
    println!("{} {} ({} of {} tiles done)", cmd.id, s["state"].as_str().unwrap_or("?"), s["tiles"]["done"], s["tiles"]["total"]);
    Ok(())
}

/// Posts `action` (drain, undrain) on a worker and prints each of its sessions' state.
pub fn worker(cmd: WorkerCmd, action: &str) -> Result<()> {
    let v = post(&cmd.farm, &format!("/v1/workers/{}/{action}", cmd.worker))?;
    for w in v["workers"].as_array().into_iter().flatten() {
        let state = if w["draining"].as_bool() == Some(true) { "draining" } else { "taking tiles" };
        println!("{} session {}: {state}, {} busy", cmd.worker, w["session"], w["busy"]);
    }
    Ok(())
}
