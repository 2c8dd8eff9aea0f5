//! The HTTP port's accept loop: hyper (through `hyper-util`) rather than `axum::serve`, for
//! what the latter does not expose — a deadline on reading a request's head, a cap on the
//! bytes and lines a head may buffer, HTTP/2's header list size — and for TLS
//! ([`crate::tls`]). Each connection's peer address goes into the request as
//! [`ConnectInfo`], which the per-client upload limits key on.
//!
//! The caps here are the hard backstop and sit above the limits [`super::limits`] checks
//! itself, so that a head between the two still gets the JSON error; one past the backstop is
//! answered by hyper alone (the bare status, then the connection closed).

use axum::Router;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::service::TowerToHyperService;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio_rustls::TlsAcceptor;
use tower::ServiceExt;

/// The bytes hyper buffers for one request head before it answers a bare 431.
pub const HARD_MAX_HEAD_BYTES: usize = 1 << 20;
/// The header lines hyper parses before it answers a bare 431.
pub const HARD_MAX_HEADERS: usize = 1024;
/// How long a client may take to send a request's head.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);

/// The hyper connection builder with the limits above.
fn builder() -> auto::Builder<TokioExecutor> {
    let mut b = auto::Builder::new(TokioExecutor::new());
    b.http1()
        .timer(TokioTimer::new())
        .header_read_timeout(HEADER_READ_TIMEOUT)
        .max_buf_size(HARD_MAX_HEAD_BYTES)
        .max_headers(HARD_MAX_HEADERS);
    b.http2().timer(TokioTimer::new()).max_header_list_size(HARD_MAX_HEAD_BYTES as u32);
    b
}

/// Serves `app` on `listener` until the process ends; with `tls`, HTTPS only.
pub async fn serve(listener: TcpListener, app: Router, tls: Option<TlsAcceptor>) {
    let builder = builder();
    loop {
        let (tcp, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of file descriptors and the like: wait rather than spin.
                tracing::warn!("HTTP port: cannot accept a connection: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = tcp.set_nodelay(true);
        let (app, builder, tls) = (app.clone(), builder.clone(), tls.clone());
        tokio::spawn(async move {
            let svc = TowerToHyperService::new(app.map_request(move |mut r: hyper::Request<Incoming>| {
                r.extensions_mut().insert(ConnectInfo(peer));
                r
            }));
            let r = match tls {
                None => builder.serve_connection_with_upgrades(TokioIo::new(tcp), svc).await,
                Some(acceptor) => match crate::tls::accept(&acceptor, tcp, peer, crate::tls::Port::Http).await {
                    Some(s) => builder.serve_connection_with_upgrades(TokioIo::new(s), svc).await,
                    None => return,
                },
            };
            if let Err(e) = r {
                tracing::debug!(peer = %peer, "HTTP connection from {peer} ended: {e}");
            }
        });
    }
}

/// The address the peer connected from, when the request came through [`serve`].
pub fn peer(req: &axum::extract::Request) -> Option<SocketAddr> {
    req.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0)
}
