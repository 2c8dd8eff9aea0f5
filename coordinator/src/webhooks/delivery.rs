//! One webhook POST: the body signed as GitHub signs its webhooks (an HMAC-SHA256 of the exact
//! body bytes under the shared secret, RFC 2104, hex in `X-Hemifarm-Signature-256:
//! sha256=<hex>`), sent, and retried with exponential backoff while a retry can help.

use super::address;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::time::Duration;

/// The signature header's name.
pub const SIGNATURE_HEADER: &str = "X-Hemifarm-Signature-256";
/// Sends of one state change to one target before it is given up.
pub const MAX_ATTEMPTS: u32 = 5;
/// The wait before the second send; it doubles for each later one (1, 2, 4, 8 s).
pub const FIRST_BACKOFF: Duration = Duration::from_secs(1);
/// How long one send may take, connect to answer.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// `sha256=` and the hex HMAC-SHA256 of `body` under `secret`: the signature header's value.
pub fn signature(secret: &[u8], body: &[u8]) -> String {
    let mut mac = Hmac::<Sha256>::new_from_slice(secret).expect("HMAC takes a key of any length");
    mac.update(body);
    format!("sha256={}", hex::encode(mac.finalize().into_bytes()))
}

/// How one send ended.
#[derive(Debug)]
pub struct Outcome {
    pub attempts: u32,
    /// The last HTTP status, if an answer came.
    pub status: Option<u16>,
    /// Why the last send failed (None: a 2xx answer).
    pub error: Option<String>,
}

/// The client every delivery uses: no redirects (a redirect could lead to a refused address
/// the check never saw), every name resolved through [`address::CheckedResolver`].
pub fn client(allow_private: bool) -> reqwest::Result<reqwest::Client> {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .timeout(SEND_TIMEOUT)
        .user_agent(concat!("hemifarm/", env!("CARGO_PKG_VERSION")))
        .dns_resolver(std::sync::Arc::new(address::CheckedResolver { allow_private }))
        .build()
}

/// POSTs `body` to `url` until a 2xx answer, a refusal a retry cannot change (a 4xx other than
/// 408 and 429, or a refused address), or [`MAX_ATTEMPTS`] sends.
pub async fn send(
    client: &reqwest::Client,
    url: &reqwest::Url,
    body: &[u8],
    secret: Option<&[u8]>,
    (event, delivery): (&str, &str),
    allow_private: bool,
) -> Outcome {
    let mut backoff = FIRST_BACKOFF;
    let mut attempts = 0;
    loop {
        attempts += 1;
        let (status, error, retry) = send_once(client, url, body, secret, (event, delivery), allow_private).await;
        if error.is_none() || !retry || attempts >= MAX_ATTEMPTS {
            return Outcome { attempts, status, error };
        }
        tracing::warn!(
            delivery,
            "webhook to {} failed, retrying in {backoff:?}: {}",
            url.host_str().unwrap_or(""),
            error.as_deref().unwrap_or("")
        );
        tokio::time::sleep(backoff).await;
        backoff *= 2;
    }
}

/// One send: (status, error, whether a retry may help).
async fn send_once(
    client: &reqwest::Client,
    url: &reqwest::Url,
    body: &[u8],
    secret: Option<&[u8]>,
    (event, delivery): (&str, &str),
    allow_private: bool,
) -> (Option<u16>, Option<String>, bool) {
    // A literal address never reaches the resolver: check it here.
    let literal = url.host_str().and_then(|h| h.trim_start_matches('[').trim_end_matches(']').parse::<std::net::IpAddr>().ok());
    if let Some(ip) = literal {
        if let (false, Some(why)) = (allow_private, address::refusal(ip)) {
            return (None, Some(format!("{ip} is a {why} address (start serve with --webhook-allow-private to allow it)")), false);
        }
    }
    let mut req = client
        .post(url.clone())
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .header("X-Hemifarm-Event", event)
        .header("X-Hemifarm-Delivery", delivery)
        .body(body.to_vec());
    if let Some(secret) = secret {
        req = req.header(SIGNATURE_HEADER, signature(secret, body));
    }
    match req.send().await {
        Ok(r) if r.status().is_success() => (Some(r.status().as_u16()), None, false),
        Ok(r) => {
            let s = r.status();
            let retry = s.is_server_error() || s.as_u16() == 408 || s.as_u16() == 429;
            (Some(s.as_u16()), Some(format!("the receiver answered {s}")), retry)
        }
        Err(e) => {
            // reqwest's Display is terse ("error sending request"); the source says why.
            let mut msg = e.to_string();
            let mut src = std::error::Error::source(&e);
            while let Some(s) = src {
                msg = format!("{msg}: {s}");
                src = s.source();
            }
            (None, Some(msg), true)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signature_is_rfc_4231s_hmac_sha256() {
        // RFC 4231, test case 2.
        assert_eq!(
            signature(b"Jefe", b"what do ya want for nothing?"),
            "sha256=5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }
}
