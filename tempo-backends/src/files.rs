//! Files of model and monitor folders: reading a card, checking a weight file against the SHA-256
//! its card recorded, and hashing.

use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use tempo_core::{Error, Result};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The card file `path` names (the file itself, or `file_name` inside that folder) and its bytes.
pub(crate) fn read_card_file(
    path: &Path,
    file_name: &str,
    action: &'static str,
) -> Result<(PathBuf, Vec<u8>)> {
    let file = if path.is_dir() { path.join(file_name) } else { path.to_path_buf() };
    let bytes = std::fs::read(&file).map_err(|source| Error::Io { action, path: file.clone(), source })?;
    Ok((file, bytes))
}

/// `path` if the file exists and, when `want` is given, has that SHA-256; else a
/// [`Error::ModelFile`] with `missing` or a truncation message ending in `fix`.
pub(crate) fn verified_file(
    path: PathBuf,
    want: Option<&String>,
    missing: &str,
    fix: &str,
) -> Result<PathBuf> {
    if !path.is_file() {
        return Err(Error::model_file(&path, missing));
    }
    if let Some(want) = want {
        let got = file_sha256(&path)?;
        if &got != want {
            return Err(Error::model_file(
                &path,
                format!(
                    "is truncated or was changed since it was written (sha256 {got}, the card says {want}): {fix}"
                ),
            ));
        }
    }
    Ok(path)
}

/// SHA-256 (hex) of `bytes`.
pub fn hex_sha256(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// SHA-256 (hex) of the file at `path`, read in blocks.
pub fn file_sha256(path: &Path) -> Result<String> {
    let mut file = std::fs::File::open(path).map_err(|source| Error::Io {
        action: "cannot read",
        path: path.to_path_buf(),
        source,
    })?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(|source| Error::Io {
            action: "cannot read",
            path: path.to_path_buf(),
            source,
        })?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}
