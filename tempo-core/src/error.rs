//! The one error type of the workspace.

use std::path::PathBuf;

/// A boxed error from a backend, a file format or a remote peer, kept as `source()`.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// `Result` with [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in tempowam. Every message says what is wrong and what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is outside its allowed range.
    #[error("invalid config: `{field}` {reason}; fix the value in your config file or flags")]
    Config {
        /// Dotted path of the field, for example `tempo.delta.min`.
        field: String,
        /// What is wrong and which values are allowed.
        reason: String,
    },
    /// A TOML file could not be parsed (this includes unknown keys).
    #[error("cannot parse config {origin}: {source}")]
    ConfigParse {
        /// Where the text came from (a path or `<string>`).
        origin: String,
        /// The parser's error, which names the line and key.
        #[source]
        source: toml::de::Error,
    },
    /// Two parts do not agree on a dimension (action dim, state dim, horizon).
    #[error("{what}: expected {expected}, got {got}; {hint}")]
    Shape {
        /// What was being checked.
        what: String,
        /// The size the receiver needs.
        expected: usize,
        /// The size it was given.
        got: usize,
        /// What to do about it.
        hint: &'static str,
    },
    /// A chunk, a state or a model output holds NaN or infinity.
    #[error(
        "{what} holds a non-finite value ({value}) at index {index}; check the model's normalisation and inputs"
    )]
    NonFinite {
        /// Which tensor.
        what: String,
        /// Flat index of the first bad value.
        index: usize,
        /// The value itself.
        value: f32,
    },
    /// A model returned a chunk with no actions.
    #[error("the model returned an empty action chunk; a chunk needs horizon >= 1 and action_dim >= 1")]
    EmptyChunk,
    /// A progress monitor returned a value outside [0, 1] or NaN.
    #[error(
        "the progress monitor returned {value} at decision {decision}; estimates must be finite and in [0, 1] (end the network with a sigmoid)"
    )]
    MonitorOutput {
        /// The value returned.
        value: f32,
        /// Decision index within the episode.
        decision: usize,
    },
    /// A task's mean demonstration length is zero, negative or not finite.
    #[error(
        "task `{task}` has T_bar = {value}; T_bar must be a positive, finite mean demonstration length in env steps"
    )]
    InvalidTBar {
        /// Task id.
        task: String,
        /// The value found.
        value: f32,
    },
    /// The model cannot provide something the execution scheme needs.
    #[error(
        "scheme `{scheme}` needs {need}, which model `{model}` does not provide; pick another scheme or model"
    )]
    Capability {
        /// The scheme's name.
        scheme: String,
        /// The model's name.
        model: String,
        /// What is missing.
        need: String,
    },
    /// A persisted calibration file exists but cannot be read or parsed. The file is left untouched.
    #[error(
        "cannot use calibration file {}: {source}; the file was left as it is: fix or delete it to start afresh", path.display()
    )]
    CalibrationFile {
        /// The file.
        path: PathBuf,
        /// Why it failed.
        #[source]
        source: BoxError,
    },
    /// A file could not be read or written.
    #[error("{action} {}: {source}; check that the path is right and that you may read and write there", path.display())]
    Io {
        /// What was being done (`cannot write`, `cannot read`).
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A model runtime or other backend failed; its own error is the source.
    #[error("{backend} failed: {source}")]
    Backend {
        /// The backend's name (`ort`, `tch`, `burn`, `remote`).
        backend: &'static str,
        /// The backend's error.
        #[source]
        source: BoxError,
    },
    /// A config names a backend that this build does not contain.
    #[error("backend `{backend}` is not compiled in: rebuild with `--features {feature}`")]
    FeatureDisabled {
        /// The backend named in the config.
        backend: &'static str,
        /// The cargo feature that enables it.
        feature: &'static str,
    },
    /// A model or monitor file (weights, model card, fixture) is missing, truncated or inconsistent.
    #[error("model file {}: {reason}{}", path.display(), in_parentheses(source.as_deref()))]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
        /// The error of the parser or runtime that refused the file, where one did (a missing key
        /// or a hash mismatch has none).
        #[source]
        source: Option<BoxError>,
    },
    /// A worker thread or remote peer that served a model went away.
    #[error("{what} disconnected; restart it (the episode in progress cannot continue)")]
    Disconnected {
        /// Which worker or peer.
        what: String,
    },
    /// A remote model server (openpi websocket protocol) refused, broke or answered wrongly.
    #[error("remote model {server}: {reason}{}", in_parentheses(source.as_deref()))]
    Remote {
        /// The server's address (`ws://host:port`).
        server: String,
        /// What went wrong and what to do.
        reason: String,
        /// The transport's or decoder's error, where there is one.
        #[source]
        source: Option<BoxError>,
    },
    /// A request that cannot be carried out as asked (a run folder that belongs to another config,
    /// a report of an empty folder); the message says what to do instead.
    #[error("{0}")]
    Refused(String),
    /// `source` failed while doing `context`; the message is the context, the cause is `source()`.
    #[error("{context}")]
    Context {
        /// What was being done (`cannot load the model in zoo/fastwam-s2`).
        context: String,
        /// Why it failed (a workspace [`Error`], an I/O or a parser error).
        #[source]
        source: BoxError,
    },
}

/// Adds what was being done to an error, keeping the error as `source()` (the workspace's
/// `anyhow::Context` for [`Error`]).
pub trait ResultExt<T> {
    /// Wraps the error in [`Error::Context`] with `context`, computed only on failure.
    fn context_with(self, context: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<BoxError>> ResultExt<T> for std::result::Result<T, E> {
    fn context_with(self, context: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| Error::Context { context: context(), source: e.into() })
    }
}

impl Error {
    /// A config error for `field`.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Config { field: field.into(), reason: reason.into() }
    }

    /// A backend error that keeps the native error as `source()`.
    pub fn backend(backend: &'static str, source: impl Into<BoxError>) -> Self {
        Error::Backend { backend, source: source.into() }
    }

    /// A [`Error::ModelFile`] for `path`, found wrong by tempowam itself (no underlying error).
    pub fn model_file(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::ModelFile { path: path.into(), reason: reason.into(), source: None }
    }

    /// A [`Error::ModelFile`] for `path` that a parser or runtime refused with `source`, kept as
    /// `source()`; the message is `reason` followed by the source's in parentheses.
    pub fn model_file_caused_by(
        path: impl Into<PathBuf>,
        reason: impl Into<String>,
        source: impl Into<BoxError>,
    ) -> Self {
        Error::ModelFile { path: path.into(), reason: reason.into(), source: Some(source.into()) }
    }

    /// A [`Error::Remote`] error for `server` with no underlying error.
    pub fn remote(server: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Remote { server: server.into(), reason: reason.into(), source: None }
    }

    /// A [`Error::Remote`] error for `server` caused by `source` (a socket or decoder error).
    pub fn remote_caused_by(
        server: impl Into<String>,
        reason: impl Into<String>,
        source: impl Into<BoxError>,
    ) -> Self {
        Error::Remote { server: server.into(), reason: reason.into(), source: Some(source.into()) }
    }

    /// A [`Error::Refused`] with its message.
    pub fn refused(message: impl Into<String>) -> Self {
        Error::Refused(message.into())
    }

    /// The innermost workspace error under any [`Error::Context`] layers (to match on its kind);
    /// `self` when the innermost cause is another crate's error.
    pub fn root(&self) -> &Error {
        match self {
            Error::Context { source, .. } => source.downcast_ref::<Error>().map_or(self, Error::root),
            e => e,
        }
    }

    /// The message with every cause under it, `outer: inner: ...`, as one line.
    pub fn chain(&self) -> String {
        let mut out = self.to_string();
        let mut cur: Option<&(dyn std::error::Error + 'static)> = std::error::Error::source(self);
        while let Some(e) = cur {
            let text = e.to_string();
            // A message that already ends with its cause (`{backend} failed: {source}`, or the
            // cause in parentheses) does not repeat it.
            if !out.ends_with(&text) && !out.ends_with(&format!("({text})")) {
                out.push_str(": ");
                out.push_str(&text);
            }
            cur = e.source();
        }
        out
    }

    /// An I/O error on `path`.
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { action, path: path.into(), source }
    }
}

/// ` (source)`, or nothing without a source.
fn in_parentheses(source: Option<&(dyn std::error::Error + Send + Sync + 'static)>) -> String {
    source.map(|e| format!(" ({e})")).unwrap_or_default()
}

/// Returns [`Error::NonFinite`] for the first NaN or infinity in `values`.
pub fn check_finite(what: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite { what: what.to_owned(), index, value: values[index] }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_finite_names_the_first_bad_index() {
        assert!(check_finite("x", &[0.0, 1.0]).is_ok());
        let err = check_finite("chunk", &[0.0, f32::INFINITY, f32::NAN]).unwrap_err();
        assert!(matches!(err, Error::NonFinite { index: 1, .. }));
        assert!(err.to_string().contains("chunk holds a non-finite value (inf) at index 1"));
    }

    #[test]
    fn a_model_file_error_keeps_its_cause_as_source() {
        use std::error::Error as _;
        let bare = Error::model_file("m/card.json", "lists no weight file for tch: export it");
        assert_eq!(bare.to_string(), "model file m/card.json: lists no weight file for tch: export it");
        assert!(bare.source().is_none());
        let cause = std::io::Error::other("unexpected end of file");
        let err = Error::model_file_caused_by("m/rpm.bpk", "cannot be loaded; re-export the monitor", cause);
        assert_eq!(
            err.to_string(),
            "model file m/rpm.bpk: cannot be loaded; re-export the monitor (unexpected end of file)"
        );
        assert_eq!(err.source().unwrap().to_string(), "unexpected end of file");
    }

    #[test]
    fn context_keeps_the_cause_and_root_finds_it() {
        use std::error::Error as _;
        let inner: Result<()> =
            Err(Error::remote("ws://127.0.0.1:9", "connection refused; start the server"));
        let err = inner.context_with(|| "backbone `ws://127.0.0.1:9`".into()).unwrap_err();
        assert_eq!(err.to_string(), "backbone `ws://127.0.0.1:9`");
        assert!(matches!(err.root(), Error::Remote { .. }));
        assert_eq!(
            err.source().unwrap().to_string(),
            "remote model ws://127.0.0.1:9: connection refused; start the server"
        );
        assert_eq!(
            err.chain(),
            "backbone `ws://127.0.0.1:9`: remote model ws://127.0.0.1:9: connection refused; start the server"
        );
    }

    #[test]
    fn chain_does_not_repeat_a_backend_s_cause() {
        let err = Error::backend("ort", std::io::Error::other("bad graph"));
        assert_eq!(err.chain(), "ort failed: bad graph");
    }

    #[test]
    fn chain_does_not_repeat_a_cause_already_in_parentheses() {
        let cause = std::io::Error::other("unexpected end of file");
        let err = Error::model_file_caused_by("m/rpm.bpk", "cannot be loaded", cause);
        assert_eq!(err.chain(), "model file m/rpm.bpk: cannot be loaded (unexpected end of file)");
    }

    #[test]
    fn feature_disabled_says_how_to_rebuild() {
        let err = Error::FeatureDisabled { backend: "tch", feature: "tch" };
        assert_eq!(err.to_string(), "backend `tch` is not compiled in: rebuild with `--features tch`");
    }
}
