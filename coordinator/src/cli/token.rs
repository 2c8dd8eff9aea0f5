//! `hemifarm token create NAME --role R | list | revoke NAME`: a farm's API users, over
//! `/v1/tokens` (admins only). `create` prints the new token alone on stdout's last line, so
//! `T=$(hemifarm token create ann --role submitter … | tail -1)` keeps it; the farm stores only
//! its hash, so it is shown this once.

use crate::cli::client::FarmArgs;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

#[derive(Args, Debug)]
pub struct TokenCmd {
    #[command(subcommand)]
    pub action: TokenAction,
    #[command(flatten)]
    pub farm: FarmArgs,
}

#[derive(Subcommand, Debug)]
pub enum TokenAction {
    /// Make a named token with a role; prints it (once) on stdout's last line.
    Create {
        /// 1 to 64 letters, digits, '.', '_' or '-'.
        name: String,
        /// viewer (reads), submitter (submits and manages its own jobs) or admin (everything).
        #[arg(long, value_parser = ["viewer", "submitter", "admin"])]
        role: String,
    },
    /// The tokens: name, role, when and by whom made.
    List {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Revoke a token: it stops working at once.
    Revoke { name: String },
}

pub fn run(cmd: TokenCmd) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async move {
        let client = cmd.farm.client()?;
        match cmd.action {
            TokenAction::Create { name, role } => {
                let body = json!({ "name": name, "role": role });
                let made = client.call(reqwest::Method::POST, "/v1/tokens", Some(&body)).await?;
                let token = made["token"].as_str().context("the farm's answer has no token")?;
                eprintln!("made token {name} ({role}); it is shown only now:");
                println!("{token}");
            }
            TokenAction::List { json } => {
                let list = client.get("/v1/tokens").await?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&list)?);
                    return Ok(());
                }
                println!("{:<24}  {:<9}  {:>14}  created by", "name", "role", "created (unix)");
                for t in list["tokens"].as_array().into_iter().flatten() {
                    println!(
                        "{:<24}  {:<9}  {:>14.0}  {}",
                        t["name"].as_str().unwrap_or(""),
                        t["role"].as_str().unwrap_or(""),
                        t["created_at"].as_f64().unwrap_or(0.0),
                        t["created_by"].as_str().unwrap_or("-")
                    );
                }
            }
            TokenAction::Revoke { name } => {
                client.call(reqwest::Method::DELETE, &format!("/v1/tokens/{name}"), None).await?;
                eprintln!("revoked {name}");
            }
        }
        Ok(())
    })
}
