//! Durable file operations shared by the journal, its watermark and the e-stop latch: a
//! change to a directory's entries (a rename, a removal) survives a power cut only once the
//! directory itself is fsynced.

use std::fs::{self, File};
use std::io::ErrorKind;
use std::path::Path;

/// Fsyncs a directory, so that the entries created, renamed or removed in it are durable.
pub(crate) fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

/// Removes `path` durably: the file is unlinked and its directory fsynced. A file that is
/// already gone is not an error.
pub(crate) fn remove_durably(path: &Path) -> std::io::Result<()> {
    match fs::remove_file(path) {
        Ok(()) => sync_dir(parent_dir(path)),
        Err(e) if e.kind() == ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// The directory that holds `path` (`.` for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}
