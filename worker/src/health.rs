//! The worker's health endpoint (`hemifarm-worker --health-listen ADDR`), for Kubernetes
//! probes: `GET /healthz` answers 200 while the worker's runtime runs; `GET /readyz` answers
//! 200 when the coordinator's gRPC port accepts a TCP connection from here, 503 otherwise.
//!
//! A worker serves no API, so this is a minimal HTTP/1.0 responder on a raw socket rather
//! than a web framework: one request per connection, then close.

use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// `host:port` of an `http://host:port[/...]` coordinator URL.
pub fn authority(url: &str) -> Option<String> {
    let rest = url.split_once("://").map(|(_, r)| r).unwrap_or(url);
    let auth = rest.split('/').next()?.to_string();
    if auth.is_empty() {
        return None;
    }
    // A bare host gets the scheme's port.
    if auth.rsplit_once(':').is_some_and(|(_, p)| p.parse::<u16>().is_ok()) {
        Some(auth)
    } else if url.starts_with("https://") {
        Some(format!("{auth}:443"))
    } else {
        Some(format!("{auth}:80"))
    }
}

/// Whether `authority` accepts a TCP connection within `timeout`.
pub async fn reachable(authority: &str, timeout: Duration) -> bool {
    matches!(tokio::time::timeout(timeout, TcpStream::connect(authority)).await, Ok(Ok(_)))
}

/// Serves the probes on `listener` forever.
pub async fn serve(listener: TcpListener, coordinator: String) {
    let target = authority(&coordinator);
    loop {
        let Ok((sock, _)) = listener.accept().await else {
            continue;
        };
        let target = target.clone();
        tokio::spawn(async move {
            let _ = tokio::time::timeout(Duration::from_secs(5), answer(sock, target)).await;
        });
    }
}

async fn answer(mut sock: TcpStream, target: Option<String>) -> std::io::Result<()> {
    let mut buf = [0u8; 1024];
    let n = sock.read(&mut buf).await?;
    let line = std::str::from_utf8(&buf[..n]).unwrap_or("");
    let path = line.split_whitespace().nth(1).unwrap_or("");
    let (status, body) = match path {
        "/healthz" => ("200 OK", "{\"status\":\"ok\"}".to_string()),
        "/readyz" => match &target {
            Some(t) if reachable(t, Duration::from_secs(2)).await => {
                ("200 OK", format!("{{\"status\":\"ready\",\"coordinator\":\"{t}\"}}"))
            }
            Some(t) => ("503 Service Unavailable", format!("{{\"status\":\"unreachable\",\"coordinator\":\"{t}\"}}")),
            None => ("503 Service Unavailable", "{\"status\":\"bad coordinator address\"}".to_string()),
        },
        _ => ("404 Not Found", "{\"status\":\"no such path\"}".to_string()),
    };
    let resp =
        format!("HTTP/1.0 {status}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
    sock.write_all(resp.as_bytes()).await?;
    sock.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn authority_takes_host_and_port_from_the_url() {
        assert_eq!(authority("http://coord:50051").as_deref(), Some("coord:50051"));
        assert_eq!(authority("http://coord:50051/x").as_deref(), Some("coord:50051"));
        assert_eq!(authority("http://coord").as_deref(), Some("coord:80"));
        assert_eq!(authority("https://coord").as_deref(), Some("coord:443"));
        assert_eq!(authority("http://[::1]:9").as_deref(), Some("[::1]:9"));
        assert_eq!(authority("http://"), None);
    }

    #[tokio::test]
    async fn probes_answer_and_readiness_follows_the_coordinator() {
        let coord = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let coord_addr = coord.local_addr().unwrap();
        let health = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let health_addr = health.local_addr().unwrap();
        tokio::spawn(serve(health, format!("http://{coord_addr}")));
        let get = |path: &'static str| async move {
            let mut s = TcpStream::connect(health_addr).await.unwrap();
            s.write_all(format!("GET {path} HTTP/1.0\r\n\r\n").as_bytes()).await.unwrap();
            let mut out = String::new();
            s.read_to_string(&mut out).await.unwrap();
            out
        };
        assert!(get("/healthz").await.starts_with("HTTP/1.0 200"));
        assert!(get("/readyz").await.starts_with("HTTP/1.0 200"));
        assert!(get("/nope").await.starts_with("HTTP/1.0 404"));
        drop(coord);
        let r = get("/readyz").await;
        assert!(r.starts_with("HTTP/1.0 503"), "{r}");
    }
}
