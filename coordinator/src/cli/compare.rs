//! `hemifarm compare`: score an EXR against a reference (relMSE, RMSE, mean-luminance ratio).

use anyhow::{Context, Result};
use clap::Args;
use hemifarm_render::film::Film;
use std::path::PathBuf;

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
    let m = hemifarm_render::image_metrics::compare(&c, &r)?;
    // Written with `writeln!` so a closed pipe (`| head`) ends the command quietly instead of
    // panicking in `println!`.
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = if cmd.json {
        let mut j = serde_json::to_value(m)?;
        j["mean_radiance"] = serde_json::json!(c.mean_radiance());
        writeln!(out, "{j}")
    } else {
        writeln!(
            out,
            "relmse          {:.6}\nrmse            {:.6}\nmean_lum_ratio  {:.6}\nmean_radiance   {:.6}\nnonfinite       {}",
            m.relmse,
            m.rmse,
            m.mean_lum_ratio,
            c.mean_radiance(),
            m.nonfinite_pixels
        )
    };
    Ok(())
}
