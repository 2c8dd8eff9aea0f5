//! Which addresses a webhook may be sent to. A coordinator usually sits inside a studio's
//! network, so a URL from a submitter must not let it POST to the coordinator's own loopback
//! services, the LAN or a cloud metadata endpoint (server-side request forgery, OWASP SSRF
//! prevention): every address a host resolves to is checked, and one refused address refuses
//! the URL, unless `serve --webhook-allow-private`. The same check runs at submission (a 400),
//! at `serve` start for `--webhook`, and in the delivery client's resolver for every send, so a
//! name that resolves elsewhere later (DNS rebinding) is refused then too.

use reqwest::Url;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};

/// Why `ip` is not a public address, or None if it is one.
pub fn refusal(ip: IpAddr) -> Option<&'static str> {
    match ip {
        IpAddr::V4(v4) => refusal_v4(v4),
        IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
            Some(v4) => refusal_v4(v4),
            None => refusal_v6(v6),
        },
    }
}

fn refusal_v4(ip: Ipv4Addr) -> Option<&'static str> {
    let o = ip.octets();
    if ip.is_loopback() {
        Some("loopback")
    } else if ip.is_private() {
        Some("private (RFC 1918)")
    } else if ip.is_link_local() {
        Some("link-local (cloud metadata lives here)")
    } else if ip.is_unspecified() || o[0] == 0 {
        Some("unspecified")
    } else if ip.is_broadcast() || ip.is_multicast() {
        Some("broadcast or multicast")
    } else if o[0] == 100 && (64..128).contains(&o[1]) {
        Some("shared (carrier-grade NAT, RFC 6598)")
    } else {
        None
    }
}

fn refusal_v6(ip: Ipv6Addr) -> Option<&'static str> {
    let first = ip.segments()[0];
    if ip.is_loopback() {
        Some("loopback")
    } else if ip.is_unspecified() {
        Some("unspecified")
    } else if first & 0xfe00 == 0xfc00 {
        Some("unique local (private)")
    } else if first & 0xffc0 == 0xfe80 {
        Some("link-local")
    } else if ip.is_multicast() {
        Some("multicast")
    } else {
        None
    }
}

/// The addresses `host` resolves to, all of them allowed (`allow_private`: any address).
pub async fn resolve(host: &str, port: u16, allow_private: bool) -> Result<Vec<SocketAddr>, String> {
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let addrs: Vec<SocketAddr> = tokio::net::lookup_host((host, port)).await.map_err(|e| format!("cannot resolve {host}: {e}"))?.collect();
    if addrs.is_empty() {
        return Err(format!("{host} resolves to no address"));
    }
    if !allow_private {
        for a in &addrs {
            if let Some(why) = refusal(a.ip()) {
                return Err(format!(
                    "{host} resolves to {}, a {why} address: webhooks go to public addresses only (start serve with --webhook-allow-private to allow it)",
                    a.ip()
                ));
            }
        }
    }
    Ok(addrs)
}

/// A webhook URL, parsed and checked: http or https, a host, and (resolved now) only allowed
/// addresses. The error says what is wrong with it.
pub async fn check_url(text: &str, allow_private: bool) -> Result<Url, String> {
    let url = Url::parse(text).map_err(|e| format!("webhook URL {text:?} is not a URL: {e}"))?;
    if !matches!(url.scheme(), "http" | "https") {
        return Err(format!("webhook URL {text:?} must be http or https, not {}", url.scheme()));
    }
    let Some(host) = url.host_str() else {
        return Err(format!("webhook URL {text:?} has no host"));
    };
    let port = url.port_or_known_default().unwrap_or(80);
    resolve(host, port, allow_private).await.map_err(|e| format!("webhook URL {text:?} refused: {e}"))?;
    Ok(url)
}

/// The delivery client's resolver: [`resolve`] for every connection it opens.
pub struct CheckedResolver {
    pub allow_private: bool,
}

impl reqwest::dns::Resolve for CheckedResolver {
    fn resolve(&self, name: reqwest::dns::Name) -> reqwest::dns::Resolving {
        let allow = self.allow_private;
        Box::pin(async move {
            let addrs = resolve(name.as_str(), 0, allow).await?;
            Ok(Box::new(addrs.into_iter()) as reqwest::dns::Addrs)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_private_link_local_and_mapped_addresses_are_refused_public_ones_not() {
        for bad in [
            "127.0.0.1",
            "10.1.2.3",
            "172.16.0.1",
            "192.168.1.1",
            "169.254.169.254",
            "0.0.0.0",
            "100.64.0.1",
            "::1",
            "fd00::1",
            "fe80::1",
            "::ffff:127.0.0.1",
            "224.0.0.1",
        ] {
            assert!(refusal(bad.parse().unwrap()).is_some(), "{bad}");
        }
        for good in ["1.1.1.1", "8.8.8.8", "100.128.0.1", "2606:4700:4700::1111"] {
            assert_eq!(refusal(good.parse().unwrap()), None, "{good}");
        }
    }

    #[tokio::test]
    async fn urls_are_checked_for_scheme_host_and_every_address() {
        let e = check_url("http://127.0.0.1:9/hook", false).await.unwrap_err();
        assert!(e.contains("loopback") && e.contains("--webhook-allow-private"), "{e}");
        assert!(check_url("http://127.0.0.1:9/hook", true).await.is_ok());
        let e = check_url("http://[::1]:9/", false).await.unwrap_err();
        assert!(e.contains("loopback"), "{e}");
        assert!(check_url("ftp://example.com/", true).await.unwrap_err().contains("http or https"));
        assert!(check_url("not a url", true).await.unwrap_err().contains("not a URL"));
        let e = check_url("http://localhost:9/", false).await.unwrap_err();
        assert!(e.contains("loopback"), "a name is resolved and checked: {e}");
    }
}
