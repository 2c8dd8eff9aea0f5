//! Worker tags (`hemifarm-worker --tag NAME`, sent in the hello): what a node offers ("gpu",
//! "bigmem", "studio-b"), matched by a job's `requires` (every tag it lists). The one check of a
//! tag's form, shared by the worker's flag, the coordinator's reading of a hello (a hello is
//! not trusted) and a job's settings.

/// The most tags a worker may declare (and a job require).
pub const MAX_TAGS: usize = 32;

/// The longest tag, bytes.
pub const MAX_TAG_LEN: usize = 64;

/// Whether `tags` are well formed: at most [`MAX_TAGS`], each 1 to [`MAX_TAG_LEN`] ASCII
/// letters, digits, `-`, `_` or `.`. The error names the bad one.
pub fn check(tags: &[String]) -> Result<(), String> {
    if tags.len() > MAX_TAGS {
        return Err(format!("{} tags, more than {MAX_TAGS}", tags.len()));
    }
    for t in tags {
        let ok = !t.is_empty() && t.len() <= MAX_TAG_LEN && t.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b));
        if !ok {
            return Err(format!("tag {t:?} must be 1 to {MAX_TAG_LEN} ASCII letters, digits, '-', '_' or '.'"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn tags_are_checked_by_form_and_count() {
        assert!(super::check(&["gpu".into(), "big-mem_2.x".into()]).is_ok());
        for bad in ["", "a b", "é", &"x".repeat(65)] {
            assert!(super::check(&[bad.to_string()]).unwrap_err().contains("tag"), "{bad:?}");
        }
        assert!(super::check(&vec!["t".to_string(); 33]).is_err());
    }
}
