//! `hemifarm certs` end to end: the files it writes run a mutual-TLS farm (serve
//! --tls-cert/--tls-key/--tls-client-ca, a worker with --tls-ca and its certificate, `hemifarm
//! submit --tls-ca`) that renders bit-identical to `hemifarm render`; and the usual mistake, a
//! self-signed CA certificate (`openssl req -x509 … -subj /CN=localhost`) as the server's, gets
//! one clear error saying what to run instead: from `serve` at start, and from `hemifarm status`
//! and the worker when some other server presents one (`CaUsedAsEndEntity`).

use hemifarm_e2e::{Proc, TempDir, assert_identical, bin, free_port, local_render, scene};
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

/// What every refusal of a CA certificate as a server's says to do instead.
const ADVICE: &str = "hemifarm certs --out DIR --host NAME";

fn certs(out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(bin("hemifarm")).arg("certs").arg("--out").arg(out).args(extra).output().unwrap()
}

#[test]
fn the_files_of_hemifarm_certs_run_a_mutual_tls_farm_bit_identical() {
    let dir = TempDir::new("certs");
    let pki = dir.path().join("pki");
    let o = certs(&pki, &["--host", "farm.example", "--worker", "render-1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["ca.pem", "coordinator.pem", "coordinator.key", "worker.pem", "worker.key"] {
        assert!(pki.join(f).is_file(), "{f} not written");
    }
    // A second run does not overwrite them without --force.
    let before = std::fs::read(pki.join("ca.pem")).unwrap();
    let o = certs(&pki, &["--host", "farm.example"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--force") && err.contains("ca.pem"), "{err}");
    assert_eq!(std::fs::read(pki.join("ca.pem")).unwrap(), before);

    let p = |f: &str| pki.join(f).display().to_string();
    let (http, grpc) = (free_port(), free_port());
    let token = "certs-e2e-token";
    let farm = Proc::start(
        "hemifarm",
        &[
            "serve",
            "--listen",
            &format!("127.0.0.1:{http}"),
            "--grpc-listen",
            &format!("127.0.0.1:{grpc}"),
            "--data-dir",
            &dir.path().join("data").display().to_string(),
            "--local-workers",
            "0",
            "--token",
            token,
            "--tls-cert",
            &p("coordinator.pem"),
            "--tls-key",
            &p("coordinator.key"),
            "--tls-client-ca",
            &p("ca.pem"),
        ],
        dir.path().join("coordinator.log"),
    );
    farm.wait_log("hemifarm: API on https://", Duration::from_secs(20));
    let _worker = Proc::start(
        "hemifarm-worker",
        &[
            "--coordinator",
            &format!("https://localhost:{grpc}"),
            "--id",
            "render-1",
            "--token",
            token,
            "--tls-ca",
            &p("ca.pem"),
            "--tls-cert",
            &p("worker.pem"),
            "--tls-key",
            &p("worker.key"),
        ],
        dir.path().join("worker.log"),
    );
    let out = dir.path().join("farm.exr");
    let o = Command::new(bin("hemifarm"))
        .args(["submit", scene("room.gltf").to_str().unwrap(), "--server", &format!("https://localhost:{http}"), "--token", token])
        .args(["--tls-ca", &p("ca.pem")])
        .args(["--width", "48", "--height", "32", "--spp", "4", "--tile", "16", "--wait", "--quiet", "-o"])
        .arg(&out)
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    assert!(o.status.success(), "submit: {}\n{}", String::from_utf8_lossy(&o.stderr), farm.log());
    let local = dir.path().join("local.exr");
    local_render(&scene("room.gltf"), &local, &["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"]);
    assert_identical(&out, &local);
}

/// A self-signed CA certificate for localhost, as `openssl req -x509 -newkey … -subj
/// /CN=localhost` makes (basicConstraints CA:TRUE), and its key, as PEM files.
fn one_liner_cert(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut p = rcgen::CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    p.distinguished_name.push(rcgen::DnType::CommonName, "localhost");
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = p.self_signed(&key).unwrap();
    let (c, k) = (dir.join("c.pem"), dir.join("k.pem"));
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    (c, k)
}

/// A bare TLS server on loopback presenting `cert` (a stand-in for a server that took it).
fn tls_server(cert: &Path, key: &Path) -> u16 {
    use rustls::pki_types::pem::PemObject;
    let certs: Vec<_> = rustls::pki_types::CertificateDer::pem_file_iter(cert).unwrap().map(|c| c.unwrap()).collect();
    let key = rustls::pki_types::PrivateKeyDer::from_pem_file(key).unwrap();
    let mut cfg = rustls::ServerConfig::builder_with_provider(Arc::new(rustls::crypto::ring::default_provider()))
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .unwrap();
    cfg.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    let cfg = Arc::new(cfg);
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for tcp in listener.incoming().flatten() {
            let cfg = cfg.clone();
            std::thread::spawn(move || {
                let _ = tcp.set_read_timeout(Some(Duration::from_secs(10)));
                let conn = rustls::ServerConnection::new(cfg).unwrap();
                let mut s = rustls::StreamOwned::new(conn, tcp);
                let mut buf = [0u8; 1024];
                // Drives the handshake until the client gives up on the certificate.
                let _ = std::io::Read::read(&mut s, &mut buf);
            });
        }
    });
    port
}

#[test]
fn a_self_signed_ca_certificate_as_the_servers_gets_one_clear_error_everywhere() {
    let dir = TempDir::new("ca-as-leaf");
    let (c, k) = one_liner_cert(dir.path());
    let (cs, ks) = (c.display().to_string(), k.display().to_string());

    // `serve` refuses it at start, saying what it is and what to run instead.
    let o = Command::new(bin("hemifarm"))
        .args(["serve", "--listen", &format!("127.0.0.1:{}", free_port()), "--grpc-listen", &format!("127.0.0.1:{}", free_port())])
        .args(["--data-dir", &dir.path().join("data").display().to_string(), "--local-workers", "0"])
        .args(["--tls-cert", &cs, "--tls-key", &ks])
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "serve started with a CA certificate: {err}");
    assert!(err.contains("is a CA certificate") && err.contains("basicConstraints CA:TRUE") && err.contains(ADVICE), "{err}");
    assert!(err.contains("c.pem"), "the file is named: {err}");

    // A client and a worker that meet such a server (trusting that certificate) get the same advice.
    let port = tls_server(&c, &k);
    let o = Command::new(bin("hemifarm"))
        .args(["status", "--server", &format!("https://localhost:{port}"), "--tls-ca", &cs])
        .env_remove("HEMIFARM_TLS_CA")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("CaUsedAsEndEntity") && err.contains(ADVICE), "{err}");
    let worker = Proc::start(
        "hemifarm-worker",
        &["--coordinator", &format!("https://localhost:{port}"), "--id", "w", "--tls-ca", &cs],
        dir.path().join("worker.log"),
    );
    worker.wait_log(ADVICE, Duration::from_secs(20));
    assert!(worker.log().contains("CaUsedAsEndEntity"), "{}", worker.log());
    assert!(!worker.log().contains("pass that CA with --tls-ca"), "the wrong hint: {}", worker.log());
}
