//! The first admin token of a farm that other machines can reach. `hemifarm serve` with no
//! `--token` and no API token is an open farm (every caller an anonymous admin): right for the
//! embedded default on loopback, which only this machine reaches (the README's one command),
//! wrong on an interface others reach. So when the API listens beyond loopback on such a
//! farm, serve makes an admin token named [`FIRST_ADMIN`], stores it hashed like any other
//! (`crate::access`), prints it once on stdout (the explanation goes to stderr, with the
//! logs) and writes it to [`TOKEN_FILE`] in the data dir, mode 0600, for this machine's
//! `hemifarm submit --token "$(cat DATA/first-admin.token)"`. The next start finds the token
//! in the store and makes none.

use crate::access::{Role, mint};
use crate::cli::private_file::write_owner_only;
use crate::farm::Farm;
use anyhow::{Context, Result};
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The first admin token's name.
pub const FIRST_ADMIN: &str = "first-admin";
/// The file in the data dir that holds it.
pub const TOKEN_FILE: &str = "first-admin.token";

/// Makes, stores and prints the first admin token if the farm needs one (see the module doc);
/// returns where it was written.
pub fn ensure(farm: &Farm, listen: SocketAddr, data_dir: &Path) -> Result<Option<PathBuf>> {
    if listen.ip().is_loopback() || !farm.access.is_open() {
        return Ok(None);
    }
    let (token, hash, rec) = mint(FIRST_ADMIN, Role::Admin, None).context("cannot draw random bytes for the first admin token")?;
    let path = data_dir.join(TOKEN_FILE);
    // A file left by an earlier first start whose token was since revoked is replaced.
    write_owner_only(&path, &format!("{token}\n"), true)
        .with_context(|| format!("cannot write the first admin token to {}", path.display()))?;
    if !farm.store.insert_token_now(&rec).context("cannot store the first admin token")? {
        anyhow::bail!(
            "a token named {FIRST_ADMIN:?} exists but was not loaded; remove it with `hemifarm token revoke` on a farm started with --token"
        );
    }
    farm.access.add(hash, rec.name, Role::Admin);
    eprintln!(
        "hemifarm: the API listens on {listen}, beyond loopback, with no --token and no API token: made the admin token {FIRST_ADMIN:?}, printed once on stdout and kept in {} (mode 0600). Use it as --token (or HEMIFARM_TOKEN); make your own with `hemifarm token create`, then `hemifarm token revoke {FIRST_ADMIN}` and delete the file.",
        path.display()
    );
    println!("{token}");
    let _ = std::io::stdout().flush();
    Ok(Some(path))
}
