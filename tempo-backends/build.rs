//! With feature `tch`, gives this crate's tests, examples and benches an rpath to libtorch's shared
//! libraries (`$LIBTORCH/lib`, and the CUDA runtime libraries the PyPI build of libtorch links
//! against), so they run without `LD_LIBRARY_PATH`. `LIBTORCH` comes from `.cargo/config.toml`
//! (`.deps/libtorch/torch`, installed by `./scripts/setup.sh`) unless the environment sets it.
//! Crates that link tempo-backends into a binary need the same lines in their own build script.
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=LIBTORCH");
    if std::env::var_os("CARGO_FEATURE_TCH").is_none() {
        return;
    }
    let libtorch = std::env::var("LIBTORCH")
        .unwrap_or_else(|_| format!("{}/../.deps/libtorch/torch", env!("CARGO_MANIFEST_DIR")));
    for dir in [format!("{libtorch}/lib"), format!("{libtorch}/../nvidia/cu13/lib")] {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
