//! Atomic file writes: a temp file beside the target, flushed, then renamed over it.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Writes `bytes` to `path` so that readers see either the old file or the new one, never a mix.
/// Creates missing parent folders.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| {
        (|| {
            let mut f = fs::File::create(tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        })()
        .map_err(|e| Error::io("cannot write", path, e))
    })
}

/// [`write_atomic`] for writers that take a path (a plotting backend, an encoder): `write` fills
/// the temp file it is given, which is then renamed over `path`; on any error the temp file is
/// removed and `path` is left as it was. The temp file is `<name>.<pid>.tmp.<extension>` beside
/// `path`, so a writer that picks its format from the extension still sees the right one.
pub fn write_atomic_with<E: From<Error>>(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::io("cannot create folder", dir, e))?;
    }
    let tmp = temp_path(path);
    let result = write(&tmp)
        .and_then(|()| fs::rename(&tmp, path).map_err(|e| Error::io("cannot write", path, e).into()));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// `<name>.<pid>.tmp.<extension>` (or `<name>.<pid>.tmp`) beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.tmp", std::process::id()));
    if let Some(ext) = path.extension() {
        name.push(".");
        name.push(ext);
    }
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub").join("f.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "two");
        let names: Vec<_> =
            fs::read_dir(path.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn a_failed_write_reports_the_path() {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir_all(dir.path().join("target-is-a-dir")).unwrap();
        let err = write_atomic(&dir.path().join("target-is-a-dir"), b"x").unwrap_err();
        assert!(err.to_string().contains("target-is-a-dir"), "{err}");
    }

    #[test]
    fn the_temp_file_keeps_the_extension_and_a_failed_writer_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.png");
        let want = format!("plot.png.{}.tmp.png", std::process::id());
        write_atomic_with(&path, |tmp| {
            assert_eq!(tmp.file_name().unwrap().to_str().unwrap(), want);
            fs::write(tmp, b"one").map_err(|e| Error::io("cannot write", tmp, e))
        })
        .unwrap();
        let err = write_atomic_with(&path, |tmp| {
            fs::write(tmp, b"half").unwrap();
            Err(Error::config("plot", "failed on purpose"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("failed on purpose"), "{err}");
        assert_eq!(fs::read_to_string(&path).unwrap(), "one");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "the temp file is removed");
    }
}
