//! The farm token: one comparison for the HTTP API and the gRPC worker endpoint.

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// Whether `given` is the farm's token, in constant time (`subtle`), so response timing
/// reveals neither a prefix nor the length: both sides are hashed to 32 bytes first, since a
/// slice comparison of unequal lengths returns early.
pub fn token_matches(expected: &str, given: &str) -> bool {
    let (a, b) = (Sha256::digest(expected.as_bytes()), Sha256::digest(given.as_bytes()));
    a.as_slice().ct_eq(b.as_slice()).into()
}

/// The token of an `Authorization: Bearer <token>` header value.
pub fn bearer(header: Option<&str>) -> Option<&str> {
    header.and_then(|v| v.strip_prefix("Bearer "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_exact_token_matches() {
        assert!(token_matches("s3cret", "s3cret"));
        for wrong in ["", "s3cre", "s3cret ", "S3cret", "s3cret\0", "x"] {
            assert!(!token_matches("s3cret", wrong), "{wrong:?}");
        }
        assert_eq!(bearer(Some("Bearer abc")), Some("abc"));
        assert_eq!(bearer(Some("Basic abc")), None);
        assert_eq!(bearer(None), None);
    }
}
