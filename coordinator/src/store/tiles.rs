//! The `tiles.bin` side of the store: finished tiles' pixels appended back to back to one file
//! per job, written with `writev` and synced before any row points at them, and read back by
//! offset for stitching. Apart from the SQLite side because its rules are the file system's
//! (what `fdatasync` and a directory sync make durable), not the database's.

use super::StoreError;
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// Makes a directory's entries (files created or renamed in it) durable.
pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(|source| StoreError::Io { path: dir.display().to_string(), source })
}

/// `write_all` over many buffers with `writev`, at most 1024 (IOV_MAX) per call.
pub(super) fn write_all_vectored(f: &mut File, bufs: &[&[u8]]) -> std::io::Result<()> {
    use std::io::IoSlice;
    for chunk in bufs.chunks(1024) {
        let mut slices: Vec<IoSlice> = chunk.iter().map(|b| IoSlice::new(b)).collect();
        let mut rest = &mut slices[..];
        while !rest.is_empty() {
            match f.write_vectored(rest) {
                Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
                Ok(n) => IoSlice::advance_slices(&mut rest, n),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
    Ok(())
}

/// Reads one stored tile's pixels.
pub fn read_tile(file: &File, offset: u64, len: u32) -> std::io::Result<Vec<u8>> {
    use std::os::unix::fs::FileExt;
    let mut buf = vec![0u8; len as usize];
    file.read_exact_at(&mut buf, offset)?;
    Ok(buf)
}
