//! Atomic JSON file writing.

use std::io::Write as _;
use std::path::Path;

use crate::RecorderError;

/// Writes `value` as pretty-printed JSON (plus a final newline) to `path` atomically:
/// the text goes to a temporary file in the same directory, is synced, and is then
/// renamed over `path`, so readers see either the old file or the complete new one.
///
/// Key order follows `serde_json`'s map (sorted unless its `preserve_order` feature is on),
/// so the output is deterministic for a given value.
pub fn write_json_atomic(path: &Path, value: &serde_json::Value) -> Result<(), RecorderError> {
    let mut text = serde_json::to_string_pretty(value).map_err(|source| RecorderError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    text.push('\n');

    let mut tmp_name = path.as_os_str().to_owned();
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp_name);

    let write = || -> std::io::Result<()> {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(text.as_bytes())?;
        file.sync_all()
    };
    if let Err(source) = write() {
        let _ = std::fs::remove_file(&tmp);
        return Err(RecorderError::Io {
            action: "writing",
            path: tmp,
            source,
        });
    }
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        RecorderError::Io {
            action: "renaming to",
            path: path.to_path_buf(),
            source,
        }
    })
}
