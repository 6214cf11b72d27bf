//! Atomic file output: the bytes go to a temporary file in the destination's folder, which is
//! flushed and then renamed over the destination, so a reader (or a crash) never sees a partial
//! file, and a failed run leaves nothing behind.

use super::IoError;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The temporary name beside `path` (hidden, with the process id, so concurrent runs differ).
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Checks, before any work is done, that `path` can be written: it names a file (not a folder)
/// whose folder exists.
pub fn check_output_path(path: &Path) -> Result<(), IoError> {
    if path.file_name().is_none() || path.as_os_str().to_string_lossy().ends_with('/') {
        return Err(IoError::new(path, "output path does not name a file"));
    }
    if path.is_dir() {
        return Err(IoError::new(path, "output path is a folder"));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(IoError::new(
            path,
            format!("output folder {} does not exist", parent.display()),
        ));
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, `fsync`, rename).
/// On failure the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    check_output_path(path)?;
    let tmp = temp_path(path);
    let write = || -> std::io::Result<()> {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::new(path, format!("cannot write: {e}"))
    })
}
