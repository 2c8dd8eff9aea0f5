//! TLS for the coordinator's two ports (`hemifarm serve --tls-cert/--tls-key`, optionally
//! `--tls-client-ca` for workers), with rustls and its ring provider: no OpenSSL at build or
//! run time.
//!
//! Both ports accept connections here rather than in tonic or hyper so that a client speaking
//! plain text to a TLS port is recognised (its first byte is not a TLS handshake record) and
//! refused with a line in the log saying so, and so that one slow or silent client cannot hold
//! up the accept loop: each handshake runs in its own task under a deadline.

use anyhow::{Context, Result, bail};
use rustls::RootCertStore;
use rustls::ServerConfig;
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::server::WebPkiClientVerifier;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::server::TlsStream;

/// Time a client has to send its first byte and finish the handshake.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// The content type of a TLS handshake record: every ClientHello starts with it.
const TLS_HANDSHAKE: u8 = 0x16;

/// The crypto provider of every TLS config of the farm (server and clients): ring, as tonic's
/// `tls-ring` and reqwest's rustls use, so no C toolchain beyond ring's own is needed (rustls
/// deprecates it only for its lack of post-quantum key exchange; aws-lc-rs would add a CMake
/// build of aws-lc).
#[allow(deprecated)]
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// The certificates of a PEM file (a chain: the leaf first), with the file named on error.
pub fn read_certs(path: &Path) -> Result<Vec<CertificateDer<'static>>> {
    let certs = CertificateDer::pem_file_iter(path)
        .with_context(|| format!("cannot read the certificate file {}", path.display()))?
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("{} is not a PEM certificate file", path.display()))?;
    if certs.is_empty() {
        bail!("{} holds no PEM certificate (-----BEGIN CERTIFICATE-----)", path.display());
    }
    Ok(certs)
}

fn read_key(path: &Path) -> Result<PrivateKeyDer<'static>> {
    PrivateKeyDer::from_pem_file(path)
        .with_context(|| format!("cannot read a PEM private key (PKCS#8, PKCS#1 or SEC1) from {}", path.display()))
}

/// Which port a config is for: the ALPN protocols it offers and how the log names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Port {
    /// The HTTP API: HTTP/2 or HTTP/1.1.
    Http,
    /// The worker endpoint: gRPC needs HTTP/2.
    Grpc,
}

impl Port {
    fn name(self) -> &'static str {
        match self {
            Port::Http => "HTTP",
            Port::Grpc => "gRPC",
        }
    }
}

/// The server config of one port. With `client_ca`, a client must present a certificate
/// signed by it (mutual TLS).
pub fn server_config(cert: &Path, key: &Path, client_ca: Option<&Path>, port: Port) -> Result<Arc<ServerConfig>> {
    let certs = read_certs(cert)?;
    if is_ca_certificate(&certs[0]) {
        bail!("--tls-cert {}: {}", cert.display(), hemifarm_worker::connect::CA_AS_SERVER_CERT);
    }
    let key = read_key(key)?;
    let builder = ServerConfig::builder_with_provider(provider())
        .with_safe_default_protocol_versions()
        .context("the TLS provider supports no protocol version")?;
    let builder = match client_ca {
        None => builder.with_no_client_auth(),
        Some(ca) => {
            let mut roots = RootCertStore::empty();
            for c in read_certs(ca)? {
                roots.add(c).with_context(|| format!("{} is not a usable CA certificate", ca.display()))?;
            }
            let verifier = WebPkiClientVerifier::builder_with_provider(Arc::new(roots), provider())
                .build()
                .with_context(|| format!("cannot verify client certificates with {}", ca.display()))?;
            builder.with_client_cert_verifier(verifier)
        }
    };
    let mut config = builder
        .with_single_cert(certs, key)
        .with_context(|| format!("the key {} does not fit the certificate {}", key_name(port), cert.display()))?;
    config.alpn_protocols = match port {
        Port::Http => vec![b"h2".to_vec(), b"http/1.1".to_vec()],
        Port::Grpc => vec![b"h2".to_vec()],
    };
    Ok(Arc::new(config))
}

/// Whether a certificate says it is a CA's (basicConstraints CA:TRUE). Clients refuse such a
/// certificate as a server's own (webpki's `CaUsedAsEndEntity`), so `serve` refuses it first,
/// saying what to use instead. A certificate that does not parse is left to rustls to judge.
pub fn is_ca_certificate(der: &CertificateDer<'_>) -> bool {
    x509_parser::parse_x509_certificate(der).is_ok_and(|(_, c)| c.is_ca())
}

fn key_name(_: Port) -> &'static str {
    "(--tls-key)"
}

/// Completes the TLS handshake of one accepted connection, or refuses it with a log line:
/// plain text on a TLS port (the HTTP port also answers it with a plain-text 400 that says to
/// use https://, since that client cannot read anything else), a failed handshake (an
/// untrusted or missing client certificate under mutual TLS), or no handshake in time.
pub async fn accept(acceptor: &TlsAcceptor, tcp: TcpStream, peer: SocketAddr, port: Port) -> Option<TlsStream<TcpStream>> {
    let r = tokio::time::timeout(HANDSHAKE_TIMEOUT, async {
        let mut first = [0u8; 1];
        let n = tcp.peek(&mut first).await.map_err(|e| format!("cannot read from it: {e}"))?;
        if n == 0 {
            return Err("it closed the connection before a handshake".to_string());
        }
        if first[0] != TLS_HANDSHAKE {
            refuse_plain(tcp, port).await;
            return Err(format!("it spoke plain text (first byte {:#04x}) to a TLS port; refused (clients must use https://)", first[0]));
        }
        acceptor.accept(tcp).await.map_err(|e| format!("the TLS handshake failed: {e}"))
    })
    .await;
    match r {
        Ok(Ok(s)) => Some(s),
        Ok(Err(why)) => {
            tracing::warn!(peer = %peer, "{} port: connection from {peer}: {why}", port.name());
            None
        }
        Err(_) => {
            tracing::warn!(peer = %peer, "{} port: connection from {peer}: no TLS handshake within {HANDSHAKE_TIMEOUT:?}; closed", port.name());
            None
        }
    }
}

/// The TLS streams of the connections `listener` accepts, each handshake in a task of its
/// own, for `tonic`'s `serve_with_incoming`.
pub fn incoming(
    listener: tokio::net::TcpListener,
    acceptor: TlsAcceptor,
    port: Port,
) -> tokio_stream::wrappers::ReceiverStream<std::io::Result<TlsStream<TcpStream>>> {
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tokio::spawn(async move {
        loop {
            let (tcp, peer) = match listener.accept().await {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!("{} port: cannot accept a connection: {e}", port.name());
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            if tx.is_closed() {
                return;
            }
            let _ = tcp.set_nodelay(true);
            let (tx, acceptor) = (tx.clone(), acceptor.clone());
            tokio::spawn(async move {
                if let Some(s) = accept(&acceptor, tcp, peer, port).await {
                    let _ = tx.send(Ok(s)).await;
                }
            });
        }
    });
    tokio_stream::wrappers::ReceiverStream::new(rx)
}

async fn refuse_plain(mut tcp: TcpStream, port: Port) {
    if port != Port::Http {
        return;
    }
    let body = r#"{"error":{"code":"tls_required","message":"this port speaks HTTPS only: use an https:// URL"}}"#;
    let resp = format!(
        "HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    // Read the request first and drain after: closing a socket with unread bytes resets it,
    // and the client would see the reset instead of the answer.
    let mut buf = [0u8; 8192];
    let _ = tokio::time::timeout(Duration::from_millis(500), tcp.read(&mut buf)).await;
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        let _ = tcp.write_all(resp.as_bytes()).await;
        let _ = tcp.shutdown().await;
        while matches!(tcp.read(&mut buf).await, Ok(n) if n > 0) {}
    })
    .await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configs_load_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let ca = rcgen::CertifiedIssuer::self_signed(ca_params(), rcgen::KeyPair::generate().unwrap()).unwrap();
        let key = rcgen::KeyPair::generate().unwrap();
        let leaf = rcgen::CertificateParams::new(vec!["localhost".into()]).unwrap().signed_by(&key, &*ca).unwrap();
        let (c, k, a) = (dir.path().join("c.pem"), dir.path().join("k.pem"), dir.path().join("ca.pem"));
        std::fs::write(&c, leaf.pem()).unwrap();
        std::fs::write(&k, key.serialize_pem()).unwrap();
        std::fs::write(&a, ca.pem()).unwrap();
        let cfg = server_config(&c, &k, None, Port::Grpc).unwrap();
        assert_eq!(cfg.alpn_protocols, vec![b"h2".to_vec()]);
        server_config(&c, &k, Some(&a), Port::Http).unwrap();
        // A key that is not the certificate's, a key file given as the certificate, a missing file.
        let other = dir.path().join("other.pem");
        std::fs::write(&other, rcgen::KeyPair::generate().unwrap().serialize_pem()).unwrap();
        let e = format!("{:#}", server_config(&c, &other, None, Port::Http).unwrap_err());
        assert!(e.contains("does not fit the certificate"), "{e}");
        let e = format!("{:#}", server_config(&k, &k, None, Port::Http).unwrap_err());
        assert!(e.contains("holds no PEM certificate"), "{e}");
        let e = format!("{:#}", server_config(&dir.path().join("nope.pem"), &k, None, Port::Http).unwrap_err());
        assert!(e.contains("cannot read the certificate file") && e.contains("nope.pem"), "{e}");
        // The CA's own certificate as the server's (what `openssl req -x509` makes): refused,
        // saying what to run instead.
        let ca_key = dir.path().join("ca.key");
        std::fs::write(&ca_key, ca.key().serialize_pem()).unwrap();
        let e = format!("{:#}", server_config(&a, &ca_key, None, Port::Http).unwrap_err());
        assert!(e.contains("is a CA certificate") && e.contains("hemifarm certs --out"), "{e}");
    }

    fn ca_params() -> rcgen::CertificateParams {
        let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
        p
    }
}
