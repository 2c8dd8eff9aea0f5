//! The bytes a glTF buffer or image URI names: a base64 `data:` URI, or a file inside the
//! scene's own folder (never outside it: a scene must not read the renderer's machine).

use base64::Engine;
use std::path::Path;

/// The bytes of a buffer's or image's URI: a base64 data URI, or (with `base_dir`) a file
/// inside the scene's folder.
pub(super) fn read_uri(uri: &str, base_dir: Option<&Path>) -> Result<Vec<u8>, String> {
    if uri.starts_with("data:") {
        let (head, payload) = uri.split_once(',').ok_or("malformed data URI (no comma)")?;
        if !head.ends_with(";base64") {
            return Err("data URI is not base64-encoded".into());
        }
        return base64::engine::general_purpose::STANDARD.decode(payload.trim()).map_err(|e| format!("data URI is not valid base64: {e}"));
    }
    let dir = base_dir.ok_or_else(|| {
        format!("refers to the external file '{uri}', which was not supplied (submit a .glb or a .gltf with embedded buffers and images)")
    })?;
    let rel = percent_decode(uri);
    let rel_path = Path::new(&rel);
    // Relative paths inside the scene's folder only: a scene must not read arbitrary files of
    // the machine that renders it.
    if rel_path.is_absolute() || rel_path.components().any(|c| matches!(c, std::path::Component::ParentDir)) {
        return Err(format!("external file '{uri}' is outside the scene's folder"));
    }
    let p = dir.join(rel_path);
    std::fs::read(&p).map_err(|e| format!("cannot read '{}': {e}", p.display()))
}

/// A URI's `%XX` escapes decoded (`percent-encoding`); invalid UTF-8 becomes U+FFFD.
fn percent_decode(s: &str) -> String {
    percent_encoding::percent_decode_str(s).decode_utf8_lossy().into_owned()
}

#[cfg(test)]
mod tests {
    use super::percent_decode;

    #[test]
    fn percent_decode_handles_escapes_and_multibyte_text() {
        assert_eq!(percent_decode("my%20scene.bin"), "my scene.bin");
        assert_eq!(percent_decode("caf%C3%A9.bin"), "café.bin");
        // A multi-byte character within two bytes after % used to be sliced mid-character (a panic).
        assert_eq!(percent_decode("a%é.bin"), "a%é.bin");
        assert_eq!(percent_decode("%é"), "%é");
        assert_eq!(percent_decode("x%aé.bin"), "x%aé.bin");
        assert_eq!(percent_decode("50%"), "50%");
        assert_eq!(percent_decode("%zz"), "%zz");
    }
}
