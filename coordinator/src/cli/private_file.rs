//! Files only their owner may read: the first admin token (`first_token`) and the TLS keys
//! (`certs`). The mode is set when the file is created (`OpenOptions::mode` does nothing to a
//! file that exists), so a file replaced is removed and created again: one left at 0644 by
//! anything else never keeps that mode.

use std::io::Write;
use std::path::Path;

/// Writes `text` to `path` as a new file of mode 0600 (on Unix) and syncs it. An existing
/// file is removed first when `replace`, and is an `AlreadyExists` error otherwise.
pub fn write_owner_only(path: &Path, text: &str, replace: bool) -> std::io::Result<()> {
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut f = match opts.open(path) {
        Err(e) if replace && e.kind() == std::io::ErrorKind::AlreadyExists => {
            std::fs::remove_file(path)?;
            opts.open(path)?
        }
        r => r?,
    };
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

#[cfg(all(test, unix))]
mod tests {
    use super::write_owner_only;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_replaced_file_is_owner_only_and_an_unreplaced_one_stays() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        std::fs::write(&p, "old").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert_eq!(write_owner_only(&p, "new", false).unwrap_err().kind(), std::io::ErrorKind::AlreadyExists);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        write_owner_only(&p, "new", true).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600);
    }
}
