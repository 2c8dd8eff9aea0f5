//! The API's token check. The comparison itself lives in [`crate::credentials`], which the
//! gRPC worker endpoint shares (the HTTP side and the gRPC side import it, not each other).

pub use crate::credentials::{bearer, token_matches};
