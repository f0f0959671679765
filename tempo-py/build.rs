//! Lets the extension module find MuJoCo's shared library in `.deps/mujoco` (and, with feature
//! `tch`, libtorch's) without `LD_LIBRARY_PATH`, as the root crate's build script does for the
//! `tempo` binary; and lets this crate's own test binaries find libpython (maturin's builds set
//! `PYO3_BUILD_EXTENSION_MODULE` and link no libpython, so they get no such rpath).
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=LIBTORCH");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    println!("cargo::rustc-link-arg=-Wl,-rpath,{root}/.deps/mujoco");
    if std::env::var_os("CARGO_FEATURE_TCH").is_some() {
        let libtorch = std::env::var("LIBTORCH").unwrap_or_else(|_| format!("{root}/.deps/libtorch/torch"));
        for dir in [format!("{libtorch}/lib"), format!("{libtorch}/../nvidia/cu13/lib")] {
            println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
    pyo3_build_config::add_libpython_rpath_link_args();
}
