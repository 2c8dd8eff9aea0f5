//! TLS end to end, with a private CA made by `rcgen`: a farm serving HTTPS and gRPC over TLS
//! renders a job submitted with `hemifarm submit --tls-ca` bit-identical to `hemifarm render`
//! (the embedded worker, and a remote one under mutual TLS); a worker or client that does not
//! trust the CA, a worker without a client certificate, and plain text on either TLS port are
//! refused, each with a message saying why.

use hemifarm_e2e::{Proc, TempDir, assert_identical, bin, free_port, local_render, scene};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// PEM files of a CA, a server certificate for localhost and a client (worker) certificate.
struct Pki {
    ca: PathBuf,
    cert: PathBuf,
    key: PathBuf,
    client_cert: PathBuf,
    client_key: PathBuf,
    other_ca: PathBuf,
}

fn ca(name: &str) -> (rcgen::CertifiedIssuer<'static, rcgen::KeyPair>, String) {
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    p.distinguished_name.push(rcgen::DnType::CommonName, name);
    let ca = rcgen::CertifiedIssuer::self_signed(p, rcgen::KeyPair::generate().unwrap()).unwrap();
    let pem = ca.pem();
    (ca, pem)
}

fn pki(dir: &Path) -> Pki {
    let (issuer, ca_pem) = ca("hemifarm test CA");
    let key = rcgen::KeyPair::generate().unwrap();
    let server =
        rcgen::CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap().signed_by(&key, &*issuer).unwrap();
    let ckey = rcgen::KeyPair::generate().unwrap();
    let mut cp = rcgen::CertificateParams::new(vec!["worker-1".to_string()]).unwrap();
    cp.distinguished_name.push(rcgen::DnType::CommonName, "worker-1");
    let client = cp.signed_by(&ckey, &*issuer).unwrap();
    let (_, other_pem) = ca("some other CA");
    let w = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    Pki {
        ca: w("ca.pem", ca_pem),
        cert: w("server.pem", server.pem()),
        key: w("server.key", key.serialize_pem()),
        client_cert: w("worker.pem", client.pem()),
        client_key: w("worker.key", ckey.serialize_pem()),
        other_ca: w("other-ca.pem", other_pem),
    }
}

struct TlsFarm {
    proc: Proc,
    http: u16,
    grpc: u16,
}

impl TlsFarm {
    fn start(dir: &Path, pki: &Pki, extra: &[&str]) -> TlsFarm {
        let (http, grpc) = (free_port(), free_port());
        let mut args: Vec<String> = ["serve", "--listen", &format!("127.0.0.1:{http}"), "--grpc-listen", &format!("127.0.0.1:{grpc}")]
            .iter()
            .map(|s| s.to_string())
            .collect();
        args.extend(["--data-dir".into(), dir.join("data").display().to_string()]);
        args.extend(["--tls-cert".into(), pki.cert.display().to_string(), "--tls-key".into(), pki.key.display().to_string()]);
        args.extend(extra.iter().map(|s| s.to_string()));
        let proc = Proc::start("hemifarm", &args, dir.join("coordinator.log"));
        proc.wait_log("hemifarm: API on https://", Duration::from_secs(20));
        TlsFarm { proc, http, grpc }
    }

    fn https(&self) -> String {
        format!("https://localhost:{}", self.http)
    }

    /// A client that trusts the test CA (and no public root).
    fn client(&self, pki: &Pki) -> reqwest::blocking::Client {
        let ca = reqwest::Certificate::from_pem(&std::fs::read(&pki.ca).unwrap()).unwrap();
        reqwest::blocking::Client::builder()
            .use_rustls_tls()
            .tls_built_in_root_certs(false)
            .add_root_certificate(ca)
            .timeout(Duration::from_secs(30))
            .build()
            .unwrap()
    }

    fn workers(&self, pki: &Pki, token: &str) -> Vec<String> {
        let v: serde_json::Value =
            self.client(pki).get(format!("{}/v1/workers", self.https())).bearer_auth(token).send().unwrap().json().unwrap();
        v["workers"].as_array().unwrap().iter().map(|w| w["id"].as_str().unwrap_or("").to_string()).collect()
    }
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// `hemifarm submit --wait` over HTTPS, then the EXR against a local render.
fn submit_and_compare(dir: &Path, farm: &TlsFarm, pki: &Pki, token: Option<&str>) {
    let out = dir.join("farm.exr");
    let mut cmd = Command::new(bin("hemifarm"));
    cmd.args(["submit", scene("room.gltf").to_str().unwrap(), "--server", &farm.https()])
        .arg("--tls-ca")
        .arg(&pki.ca)
        .args(["--width", "48", "--height", "32", "--spp", "4", "--tile", "16", "--wait", "--quiet", "-o"])
        .arg(&out)
        .env_remove("HEMIFARM_TOKEN");
    if let Some(t) = token {
        cmd.args(["--token", t]);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "submit over https failed: {}", String::from_utf8_lossy(&o.stderr));
    let local = dir.join("local.exr");
    local_render(&scene("room.gltf"), &local, &["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"]);
    assert_identical(&out, &local);
}

#[test]
fn a_tls_farm_with_its_embedded_worker_renders_bit_identical_and_refuses_plain_text_and_strangers() {
    let dir = TempDir::new("tls");
    let pki = pki(dir.path());
    let farm = TlsFarm::start(dir.path(), &pki, &["--local-workers", "2"]);
    submit_and_compare(dir.path(), &farm, &pki, None);

    // `hemifarm status` over https: fine with the CA, refused with a hint without it.
    let status = |ca: Option<&Path>| {
        let mut c = Command::new(bin("hemifarm"));
        c.args(["status", "--server", &farm.https()]).env_remove("HEMIFARM_TLS_CA");
        if let Some(ca) = ca {
            c.arg("--tls-ca").arg(ca);
        }
        c.output().unwrap()
    };
    let o = status(Some(&pki.ca));
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("done"), "{o:?}");
    for ca in [None, Some(pki.other_ca.as_path())] {
        let o = status(ca);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("--tls-ca"), "status trusting {ca:?}: {err}");
    }

    // A plain-HTTP client against the HTTPS port is refused, and the server says so.
    let r = reqwest::blocking::get(format!("http://127.0.0.1:{}/healthz", farm.http)).unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let body: serde_json::Value = r.json().unwrap();
    assert_eq!(body["error"]["code"], "tls_required", "{body}");
    farm.proc.wait_log("spoke plain text", Duration::from_secs(10));

    // A worker dialling the TLS gRPC port in plain text never gets a session.
    let n = farm.proc.log().matches("spoke plain text").count();
    let plain = Proc::start(
        "hemifarm-worker",
        &strings(&["--coordinator", &format!("http://127.0.0.1:{}", farm.grpc), "--id", "plain"]),
        dir.path().join("plain.log"),
    );
    let t = Instant::now();
    while farm.proc.log().matches("spoke plain text").count() == n {
        assert!(t.elapsed() < Duration::from_secs(15), "no refusal logged:\n{}", farm.proc.log());
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(farm.proc.log().contains("gRPC port"), "{}", farm.proc.log());
    plain.wait_log("retrying in", Duration::from_secs(15));

    // A worker that does not trust the farm's CA fails with a message naming the fix.
    let stranger = Proc::start(
        "hemifarm-worker",
        &strings(&["--coordinator", &format!("https://localhost:{}", farm.grpc), "--id", "stranger"]),
        dir.path().join("stranger.log"),
    );
    stranger.wait_log("pass that CA with --tls-ca", Duration::from_secs(15));
    assert!(stranger.log().contains("UnknownIssuer"), "{}", stranger.log());
    let ids = farm.workers(&pki, "");
    assert!(!ids.iter().any(|i| i == "stranger" || i == "plain"), "{ids:?}");
}

#[test]
fn under_mutual_tls_only_a_worker_with_a_certificate_from_the_client_ca_gets_in() {
    let dir = TempDir::new("mtls");
    let pki = pki(dir.path());
    let token = "tls-e2e-token";
    let ca = pki.ca.display().to_string();
    let farm = TlsFarm::start(dir.path(), &pki, &["--local-workers", "0", "--token", token, "--tls-client-ca", &ca]);
    let grpc = format!("https://localhost:{}", farm.grpc);

    // The token and the CA, but no client certificate: refused at the handshake.
    let no_cert = Proc::start(
        "hemifarm-worker",
        &strings(&["--coordinator", &grpc, "--id", "no-cert", "--token", token, "--tls-ca", &ca]),
        dir.path().join("no-cert.log"),
    );
    farm.proc.wait_log("the TLS handshake failed", Duration::from_secs(15));
    no_cert.wait_log("retrying in", Duration::from_secs(15));

    // With its certificate it connects and renders.
    let good = Proc::start(
        "hemifarm-worker",
        &strings(&[
            "--coordinator",
            &grpc,
            "--id",
            "worker-1",
            "--token",
            token,
            "--tls-ca",
            &ca,
            "--tls-cert",
            &pki.client_cert.display().to_string(),
            "--tls-key",
            &pki.client_key.display().to_string(),
        ]),
        dir.path().join("worker-1.log"),
    );
    let t = Instant::now();
    while !farm.workers(&pki, token).iter().any(|i| i == "worker-1") {
        assert!(t.elapsed() < Duration::from_secs(20), "worker-1 never connected:\n{}", good.log());
        std::thread::sleep(Duration::from_millis(100));
    }
    submit_and_compare(dir.path(), &farm, &pki, Some(token));
    assert_eq!(farm.workers(&pki, token), vec!["worker-1".to_string()], "only the worker with a certificate is in");
    drop(no_cert);
}
