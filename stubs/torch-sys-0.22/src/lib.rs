//! Empty stand-in: burn's own `tch` backend is not supported in this workspace; use tempowam's
//! `tch` runtime (tch 0.26, libtorch 2.13) instead.
compile_error!("burn's `tch` backend is not supported here: use tempo-backends' `tch` feature instead");
