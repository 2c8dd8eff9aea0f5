//! `hemifarm certs --out DIR --host NAME…`: a private CA and the certificates a TLS farm needs,
//! made with `rcgen` (ECDSA P-256), so nobody has to get `openssl` right:
//!
//! ```text
//! DIR/ca.pem                            the CA: --tls-ca of clients and workers, --tls-client-ca of serve
//! DIR/coordinator.pem, coordinator.key  serve --tls-cert / --tls-key (names: every --host, localhost, 127.0.0.1)
//! DIR/worker.pem, worker.key            hemifarm-worker --tls-cert / --tls-key (mutual TLS)
//! ```
//!
//! The coordinator's certificate is an end-entity certificate (basicConstraints CA:FALSE,
//! extended key usage serverAuth) signed by the CA, which is what TLS clients insist on: the
//! one-liner `openssl req -x509 … -subj /CN=localhost` makes a self-signed *CA* certificate,
//! which they refuse as a server's own (`CaUsedAsEndEntity`, RFC 5280 §4.2.1.9). The CA's
//! private key is not written: nobody can mint further certificates from DIR (run the command
//! again for a new set).

use crate::cli::private_file::write_owner_only;
use anyhow::{Context, Result, bail};
use clap::Args;
use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose, SanType,
};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct CertsCmd {
    /// Directory to write ca.pem, coordinator.pem/.key and worker.pem/.key into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// A name workers and clients dial the coordinator by (DNS name or IP address); repeat for
    /// more. localhost and 127.0.0.1 are always added (probes and clients on the same machine).
    #[arg(long = "host", required = true, value_name = "NAME")]
    pub hosts: Vec<String>,
    /// The worker certificate's name (its common name and subject alternative name).
    #[arg(long, default_value = "worker")]
    pub worker: String,
    /// Days the coordinator's and the worker's certificates are valid (the CA's: 10 years).
    #[arg(long, default_value_t = 825)]
    pub days: u32,
    /// Replace certificate files already in --out.
    #[arg(long)]
    pub force: bool,
}

/// The five PEM texts `hemifarm certs` writes.
#[derive(Debug)]
pub struct Pki {
    pub ca: String,
    pub coordinator_cert: String,
    pub coordinator_key: String,
    pub worker_cert: String,
    pub worker_key: String,
}

/// The CA's validity, days.
const CA_DAYS: i64 = 3650;

/// The file names, in the order [`Pki::files`] gives them; the keys are written owner-only.
pub const FILES: [&str; 5] = ["ca.pem", "coordinator.pem", "coordinator.key", "worker.pem", "worker.key"];

impl Pki {
    fn files(&self) -> [(&'static str, &str); 5] {
        [
            (FILES[0], &self.ca),
            (FILES[1], &self.coordinator_cert),
            (FILES[2], &self.coordinator_key),
            (FILES[3], &self.worker_cert),
            (FILES[4], &self.worker_key),
        ]
    }
}

/// The subject alternative names of `names`: an IP address where one parses, else a DNS name
/// (refused, naming it, when it is neither).
fn sans(names: &[String]) -> Result<Vec<SanType>> {
    names
        .iter()
        .map(|n| match n.parse::<std::net::IpAddr>() {
            Ok(ip) => Ok(SanType::IpAddress(ip)),
            Err(_) => {
                let ok = !n.is_empty() && n.len() <= 253 && n.chars().all(|c| c.is_ascii_alphanumeric() || "-.*".contains(c));
                if !ok {
                    bail!("--host {n:?} is neither an IP address nor a DNS name (letters, digits, '-', '.')");
                }
                let name = n.clone().try_into().map_err(|e| anyhow::anyhow!("--host {n:?} is not a DNS name: {e:?}"))?;
                Ok(SanType::DnsName(name))
            }
        })
        .collect()
}

fn validity(p: &mut CertificateParams, days: i64) {
    let now = time::OffsetDateTime::now_utc();
    // A little slack back in time for clocks that are behind.
    p.not_before = now - time::Duration::hours(1);
    p.not_after = now + time::Duration::days(days);
}

/// An end-entity certificate for `names`, signed by `ca`, with extended key usage `eku`.
fn leaf(
    ca: &CertifiedIssuer<'_, KeyPair>,
    cn: &str,
    names: &[String],
    eku: ExtendedKeyUsagePurpose,
    days: u32,
) -> Result<(String, String)> {
    let mut p = CertificateParams::default();
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(DnType::CommonName, cn);
    p.subject_alt_names = sans(names)?;
    p.is_ca = IsCa::ExplicitNoCa;
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![eku];
    p.use_authority_key_identifier_extension = true;
    validity(&mut p, days as i64);
    let key = KeyPair::generate()?;
    let cert = p.signed_by(&key, &**ca).with_context(|| format!("cannot sign the certificate of {cn}"))?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// A new CA and the coordinator's (for `hosts` plus localhost and 127.0.0.1) and a worker's
/// certificates signed by it.
pub fn make(hosts: &[String], worker: &str, days: u32) -> Result<Pki> {
    if !(1..=3650).contains(&days) {
        bail!("--days {days} must be within 1..=3650");
    }
    let mut names: Vec<String> = Vec::new();
    for h in hosts.iter().map(|h| h.trim().to_string()).chain(["localhost".to_string(), "127.0.0.1".to_string()]) {
        if !names.contains(&h) {
            names.push(h);
        }
    }
    let mut p = CertificateParams::default();
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(DnType::CommonName, "hemifarm CA");
    // Path length 0: this CA signs end-entity certificates only.
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    validity(&mut p, CA_DAYS);
    let ca = CertifiedIssuer::self_signed(p, KeyPair::generate()?).context("cannot make the CA certificate")?;
    let (coordinator_cert, coordinator_key) = leaf(&ca, &names[0], &names, ExtendedKeyUsagePurpose::ServerAuth, days)?;
    let (worker_cert, worker_key) = leaf(&ca, worker, &[worker.to_string()], ExtendedKeyUsagePurpose::ClientAuth, days)?;
    Ok(Pki { ca: ca.pem(), coordinator_cert, coordinator_key, worker_cert, worker_key })
}

/// Writes `text` to `path`, readable by its owner only when `secret` (a replaced key too:
/// [`write_owner_only`] creates it again), replacing an existing file only when `force`.
fn write_file(path: &Path, text: &str, secret: bool, force: bool) -> Result<()> {
    if secret {
        return write_owner_only(path, text, force).with_context(|| format!("cannot write {}", path.display()));
    }
    let mut o = std::fs::OpenOptions::new();
    o.write(true);
    if force {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    let mut f = o.open(path).with_context(|| format!("cannot write {}", path.display()))?;
    std::io::Write::write_all(&mut f, text.as_bytes()).with_context(|| format!("cannot write {}", path.display()))?;
    f.sync_all().with_context(|| format!("cannot write {}", path.display()))
}

pub fn run(cmd: CertsCmd) -> Result<()> {
    let pki = make(&cmd.hosts, &cmd.worker, cmd.days)?;
    std::fs::create_dir_all(&cmd.out).with_context(|| format!("cannot create {}", cmd.out.display()))?;
    if !cmd.force {
        let present: Vec<String> = FILES.iter().filter(|f| cmd.out.join(f).exists()).map(|f| f.to_string()).collect();
        if !present.is_empty() {
            bail!("{} already holds {}: pass --force to replace them, or choose another --out", cmd.out.display(), present.join(", "));
        }
    }
    for (name, text) in pki.files() {
        write_file(&cmd.out.join(name), text, name.ends_with(".key"), cmd.force)?;
    }
    let d = |f: &str| cmd.out.join(f).display().to_string();
    eprintln!("wrote {} into {}", FILES.join(", "), cmd.out.display());
    eprintln!(
        "  hemifarm serve --tls-cert {} --tls-key {} [--tls-client-ca {}] …",
        d("coordinator.pem"),
        d("coordinator.key"),
        d("ca.pem")
    );
    eprintln!(
        "  hemifarm-worker --coordinator https://{}:50051 --tls-ca {} [--tls-cert {} --tls-key {}] …",
        cmd.hosts[0],
        d("ca.pem"),
        d("worker.pem"),
        d("worker.key")
    );
    eprintln!("  hemifarm submit|status --server https://{}:8080 --tls-ca {} …", cmd.hosts[0], d("ca.pem"));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coordinator_certificate_is_an_end_entity_for_every_host_and_the_ca_a_ca() {
        use rustls::pki_types::pem::PemObject;
        let pki = make(&["farm.example".into(), "10.0.0.7".into(), "localhost".into()], "w1", 30).unwrap();
        let der = |pem: &str| rustls::pki_types::CertificateDer::from_pem_slice(pem.as_bytes()).unwrap();
        let (ca, leaf, worker) = (der(&pki.ca), der(&pki.coordinator_cert), der(&pki.worker_cert));
        let parse = |d: &rustls::pki_types::CertificateDer<'static>| x509_parser::parse_x509_certificate(d).unwrap().1.is_ca();
        assert!(parse(&ca));
        assert!(!parse(&leaf) && !parse(&worker));
        let (_, c) = x509_parser::parse_x509_certificate(&leaf).unwrap();
        let names = format!("{:?}", c.subject_alternative_name().unwrap().unwrap().value.general_names);
        for n in ["farm.example", "localhost", "10.0.0.7", "127.0.0.1"] {
            assert!(names.contains(n) || names.contains(&n.replace('.', ", ")), "{n} missing in {names}");
        }
        // Each name once, though localhost was given too.
        assert_eq!(names.matches("localhost").count(), 1, "{names}");
        // The coordinator's config loads from them, with the CA as the client CA.
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in pki.files() {
            write_file(&dir.path().join(name), text, name.ends_with(".key"), false).unwrap();
        }
        let p = |f: &str| dir.path().join(f);
        crate::tls::server_config(&p("coordinator.pem"), &p("coordinator.key"), Some(&p("ca.pem")), crate::tls::Port::Grpc).unwrap();
        // Not overwritten without --force.
        assert!(write_file(&p("ca.pem"), "x", false, false).is_err());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(p("worker.key")).unwrap().permissions().mode() & 0o777, 0o600);
        }
    }

    #[test]
    fn bad_hosts_and_days_are_refused_by_name() {
        let e = format!("{:#}", make(&["bad host!".into()], "w", 30).unwrap_err());
        assert!(e.contains("bad host!"), "{e}");
        assert!(make(&["ok".into()], "w", 0).is_err());
    }
}
