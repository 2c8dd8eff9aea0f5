//! `hemifarm compare`: score an EXR against a reference (relMSE, RMSE, mean-luminance ratio).

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use worker::film::Film;

#[derive(Args, Debug)]
pub struct CompareCmd {
    /// The candidate EXR.
    pub candidate: PathBuf,
    /// The reference EXR (same size or an integer fraction of the candidate's).
    pub reference: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: CompareCmd) -> Result<()> {
    let c = Film::read_exr(&cmd.candidate).with_context(|| format!("cannot read {}", cmd.candidate.display()))?;
    let r = Film::read_exr(&cmd.reference).with_context(|| format!("cannot read {}", cmd.reference.display()))?;
    let m = worker::metrics::compare(&c, &r)?;
    if cmd.json {
        let mut j = serde_json::to_value(m)?;
        j["mean_radiance"] = serde_json::json!(c.mean_radiance());
        println!("{j}");
    } else {
        println!("relmse          {:.6}", m.relmse);
        println!("rmse            {:.6}", m.rmse);
        println!("mean_lum_ratio  {:.6}", m.mean_lum_ratio);
        println!("mean_radiance   {:.6}", c.mean_radiance());
        println!("nonfinite       {}", m.nonfinite_pixels);
    }
    Ok(())
}
