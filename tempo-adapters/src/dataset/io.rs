//! File access with errors that name the file: JSON, JSON lines and parquet.

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tempo_core::{BoxError, Error, Result};

/// A format or library error together with the file it concerns; the library error is `source()`.
#[derive(Debug)]
pub struct FileError {
    path: PathBuf,
    source: BoxError,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(self.source.as_ref())
    }
}

/// `backend` failed on `path`; keeps `source` as the native error.
pub fn file_error(backend: &'static str, path: &Path, source: impl Into<BoxError>) -> Error {
    Error::backend(backend, FileError { path: path.to_path_buf(), source: source.into() })
}

/// The file at `path` does not hold what a LeRobot dataset needs.
pub fn format_error(path: &Path, what: impl Into<String>) -> Error {
    file_error("lerobot dataset", path, what.into())
}

fn open(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| Error::io("cannot read", path, e))
}

/// Parses the JSON file at `path`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| file_error("json", path, e))
}

/// Parses every non-blank line of the JSON-lines file at `path`.
pub fn read_jsonl<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let reader = BufReader::new(open(path)?);
    let mut out = Vec::new();
    for (n, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| Error::io("cannot read", path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let value = serde_json::from_str(&line)
            .map_err(|e| file_error("json", path, format!("line {}: {e}", n + 1)))?;
        out.push(value);
    }
    Ok(out)
}

/// JSON with four-space indentation, as LeRobot's `write_json` (`json.dump(indent=4)`) writes it.
pub fn to_json_bytes<T: Serialize>(value: &T, path: &Path) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
    let mut ser = serde_json::Serializer::with_formatter(&mut out, fmt);
    value.serialize(&mut ser).map_err(|e| file_error("json", path, e))?;
    out.push(b'\n');
    Ok(out)
}

/// Writes `bytes` to a new file at `path` and syncs it (the dataset folder is renamed into place
/// later, so the file itself needs no temp-and-rename).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    create_parent(path)?;
    let mut f = File::create(path).map_err(|e| Error::io("cannot write", path, e))?;
    f.write_all(bytes).and_then(|()| f.sync_all()).map_err(|e| Error::io("cannot write", path, e))
}

/// Creates the parent folder of `path`.
pub fn create_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create folder", dir, e))?;
    }
    Ok(())
}

/// Every record batch of the parquet file at `path`.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = open(path)?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| file_error("parquet", path, e))?;
    reader.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| file_error("parquet", path, e))
}

/// A parquet file being written: snappy-compressed, as LeRobot writes them.
pub struct ParquetFile {
    path: PathBuf,
    writer: ArrowWriter<File>,
}

impl fmt::Debug for ParquetFile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ParquetFile").field("path", &self.path).finish_non_exhaustive()
    }
}

impl ParquetFile {
    /// Creates `path` for batches of `schema`. The schema's metadata (`pandas`, `huggingface`) is
    /// stored twice, as pyarrow does: inside the encoded arrow schema, which pyarrow reads, and as
    /// the file's own key-value metadata, which other parquet readers show.
    pub fn create(path: &Path, schema: arrow_schema::SchemaRef) -> Result<Self> {
        create_parent(path)?;
        let file = File::create(path).map_err(|e| Error::io("cannot write", path, e))?;
        let kv = schema.metadata().iter().map(|(k, v)| KeyValue::new(k.to_owned(), v.to_owned())).collect();
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_key_value_metadata(Some(kv))
            .build();
        let writer =
            ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| file_error("parquet", path, e))?;
        Ok(ParquetFile { path: path.to_path_buf(), writer })
    }

    /// Writes `batch` as one row group of its own.
    pub fn write_row_group(&mut self, batch: &RecordBatch) -> Result<()> {
        self.writer
            .write(batch)
            .and_then(|()| self.writer.flush())
            .map_err(|e| file_error("parquet", &self.path, e))
    }

    /// Bytes written so far.
    pub fn bytes_written(&self) -> usize {
        self.writer.bytes_written()
    }

    /// Writes the footer and syncs the file.
    pub fn close(self) -> Result<()> {
        let path = self.path;
        let file = self.writer.into_inner().map_err(|e| file_error("parquet", &path, e))?;
        file.sync_all().map_err(|e| Error::io("cannot write", &path, e))
    }
}

/// Writes `batch` as a whole parquet file.
pub fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let mut file = ParquetFile::create(path, batch.schema())?;
    file.write_row_group(batch)?;
    file.close()
}
