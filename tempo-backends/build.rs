//! With feature `tch`: checks that libtorch is installed, and gives this crate's tests, examples and
//! benches an rpath to its shared libraries (`$LIBTORCH/lib`, and the CUDA runtime libraries the
//! PyPI build of libtorch links against) so they run without `LD_LIBRARY_PATH`. `LIBTORCH` comes
//! from `.cargo/config.toml` (`.deps/libtorch/torch`, installed by `./scripts/setup.sh`) unless the
//! environment sets it. A crate that links tempo-backends into a binary or test with `tch` on needs
//! the same rpath lines in its own build script (rpaths do not propagate to dependents).
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=LIBTORCH");
    if std::env::var_os("CARGO_FEATURE_TCH").is_none() {
        return;
    }
    let libtorch = std::env::var("LIBTORCH")
        .unwrap_or_else(|_| format!("{}/../.deps/libtorch/torch", env!("CARGO_MANIFEST_DIR")));
    if !std::path::Path::new(&libtorch).join("lib/libtorch_cpu.so").is_file() {
        panic!(
            "libtorch 2.13.0 is not installed in {libtorch} (LIBTORCH): run ./scripts/setup.sh from the repository \
             root (it fetches it from the PyPI wheel torch==2.13.0), then build again"
        );
    }
    for dir in [format!("{libtorch}/lib"), format!("{libtorch}/../nvidia/cu13/lib")] {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
