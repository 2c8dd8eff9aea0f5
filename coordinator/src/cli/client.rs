//! The HTTP client behind `hemifarm submit`, `status`, `token` and the control commands:
//! http:// or https:// (rustls; the public web roots, or only the private CA of `--tls-ca`).
//! Job documents are read as the API's own types ([`JobStatus`], [`JobList`]), so a field the
//! client needs is one the server sends.

use crate::http::types::{JobList, JobStatus};
use anyhow::{Context, Result, bail};
use clap::Args;
use eventsource_stream::Eventsource;
use futures::StreamExt;
use serde_json::Value;
use std::path::Path;

pub struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

impl Client {
    pub fn new(server: &str, token: Option<String>) -> Result<Client> {
        Client::with_tls(server, token, None)
    }

    /// With `ca` (a PEM file), an https:// server's certificate must be signed by that CA.
    pub fn with_tls(server: &str, token: Option<String>, ca: Option<&Path>) -> Result<Client> {
        let base = server.trim_end_matches('/').to_string();
        let https = base.starts_with("https://");
        if !(https || base.starts_with("http://")) {
            bail!("--server {server:?} must be an http:// or https:// URL");
        }
        let mut b = reqwest::Client::builder().use_rustls_tls();
        if let Some(ca) = ca {
            if !https {
                bail!("--tls-ca {} was given, so --server {server:?} must be an https:// URL", ca.display());
            }
            let pem = std::fs::read(ca).with_context(|| format!("cannot read the CA certificate {} (--tls-ca)", ca.display()))?;
            let certs = reqwest::Certificate::from_pem_bundle(&pem)
                .with_context(|| format!("{} is not a PEM certificate file (--tls-ca)", ca.display()))?;
            if certs.is_empty() {
                bail!("{} holds no PEM certificate (--tls-ca)", ca.display());
            }
            b = b.tls_built_in_root_certs(false);
            for c in certs {
                b = b.add_root_certificate(c);
            }
        }
        Ok(Client { http: b.build()?, base, token: token.filter(|t| !t.is_empty()) })
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    async fn send(&self, r: reqwest::RequestBuilder) -> Result<reqwest::Response> {
        let resp = r.send().await.map_err(|e| {
            let mut why = anyhow::Error::from(e).context(format!("cannot reach the farm at {}", self.base));
            let text = format!("{why:#}");
            if text.contains("CaUsedAsEndEntity") {
                why = why.context(hemifarm_worker::connect::CA_AS_SERVER_CERT);
            } else if text.contains("UnknownIssuer") {
                why = why.context("the farm's certificate is not signed by a CA this client trusts: pass that CA with --tls-ca");
            }
            why
        })?;
        if resp.status().is_success() {
            return Ok(resp);
        }
        let status = resp.status();
        let body: Value = resp.json().await.unwrap_or(Value::Null);
        let e = &body["error"];
        bail!("the farm answered {status}: {} ({})", e["message"].as_str().unwrap_or("no message"), e["code"].as_str().unwrap_or("?"))
    }

    /// `POST /v1/jobs`: the scene and its `settings` part (a `JobSpec::to_json`); the new
    /// job's status.
    pub async fn submit(&self, scene: Vec<u8>, file_name: String, settings: &Value) -> Result<JobStatus> {
        let form = reqwest::multipart::Form::new()
            .part("scene", reqwest::multipart::Part::bytes(scene).file_name(file_name))
            .text("settings", settings.to_string());
        let r = self.req(reqwest::Method::POST, "/v1/jobs").multipart(form);
        Ok(self.send(r).await?.json().await.context("the farm's answer to a submission is not a job status")?)
    }

    /// `method` on `path` with an optional JSON body; the answer's JSON (`null` for a 204).
    pub async fn call(&self, method: reqwest::Method, path: &str, body: Option<&Value>) -> Result<Value> {
        let mut r = self.req(method, path);
        if let Some(b) = body {
            r = r.json(b);
        }
        let resp = self.send(r).await?;
        if resp.status() == reqwest::StatusCode::NO_CONTENT {
            return Ok(Value::Null);
        }
        Ok(resp.json().await?)
    }

    /// Any JSON route, untyped (ops routes, health).
    pub async fn get(&self, path: &str) -> Result<Value> {
        Ok(self.send(self.req(reqwest::Method::GET, path)).await?.json().await?)
    }

    /// `GET /v1/jobs/{id}`.
    pub async fn job(&self, id: &str) -> Result<JobStatus> {
        let r = self.send(self.req(reqwest::Method::GET, &format!("/v1/jobs/{id}"))).await?;
        Ok(r.json().await.with_context(|| format!("the farm's status of job {id} is not a job status"))?)
    }

    /// `GET /v1/jobs`: every job, newest first.
    pub async fn jobs(&self) -> Result<JobList> {
        Ok(self.send(self.req(reqwest::Method::GET, "/v1/jobs")).await?.json().await.context("the farm's job list is not a job list")?)
    }

    /// Streams the result EXR into `out` (via a temporary name, then a rename).
    pub async fn download(&self, id: &str, out: &Path) -> Result<u64> {
        let resp = self.send(self.req(reqwest::Method::GET, &format!("/v1/jobs/{id}/result"))).await?;
        let tmp = out.with_extension("partial");
        let mut f = tokio::fs::File::create(&tmp).await.with_context(|| format!("cannot write {}", tmp.display()))?;
        let mut n = 0u64;
        let mut body = resp.bytes_stream();
        while let Some(chunk) = body.next().await {
            let chunk = chunk?;
            n += chunk.len() as u64;
            tokio::io::AsyncWriteExt::write_all(&mut f, &chunk).await?;
        }
        tokio::io::AsyncWriteExt::flush(&mut f).await?;
        drop(f);
        tokio::fs::rename(&tmp, out).await.with_context(|| format!("cannot write {}", out.display()))?;
        Ok(n)
    }

    /// Follows `/v1/jobs/{id}/events`, calling `on` for each (event, status); returns the
    /// last status when the stream ends (None if none came: a `deleted` event carries no
    /// status). The stream is parsed by `eventsource-stream`.
    pub async fn follow(&self, id: &str, mut on: impl FnMut(&str, &JobStatus)) -> Result<Option<JobStatus>> {
        let resp = self.send(self.req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))).await?;
        let mut events = resp.bytes_stream().eventsource();
        let mut last = None;
        while let Some(ev) = events.next().await {
            let ev = ev.with_context(|| format!("the event stream of job {id} broke"))?;
            if ev.data.is_empty() || ev.event == "deleted" {
                continue;
            }
            let st: JobStatus =
                serde_json::from_str(&ev.data).with_context(|| format!("job {id}'s {} event is not a job status", ev.event))?;
            on(&ev.event, &st);
            last = Some(st);
        }
        Ok(last)
    }
}

/// How to reach a farm as whom: shared by every command that calls the API for someone.
#[derive(Args, Debug)]
pub struct FarmArgs {
    /// The coordinator's HTTP address.
    #[arg(long, env = "HEMIFARM_SERVER", default_value = "http://127.0.0.1:8080", global = true)]
    pub server: String,
    /// Your token (an admin's for `token`).
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true, global = true)]
    pub token: Option<String>,
    /// PEM CA that signed an https:// farm's certificate (default: the public web roots).
    #[arg(long, env = "HEMIFARM_TLS_CA", global = true)]
    pub tls_ca: Option<std::path::PathBuf>,
}

impl FarmArgs {
    pub fn client(&self) -> Result<Client> {
        Client::with_tls(&self.server, self.token.clone(), self.tls_ca.as_deref())
    }
}
