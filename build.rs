//! Lets the `tempo` binary, tests and examples find MuJoCo's shared library in `.deps/mujoco` and,
//! with feature `tch`, libtorch's in `.deps/libtorch` (both installed by `./scripts/setup.sh`)
//! without `LD_LIBRARY_PATH`. `LIBTORCH` comes from `.cargo/config.toml` unless the environment
//! sets it; the rpaths to libtorch are emitted whatever the features (they are unused without tch).
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=LIBTORCH");
    let root = env!("CARGO_MANIFEST_DIR");
    println!("cargo::rustc-link-arg=-Wl,-rpath,{root}/.deps/mujoco");
    let libtorch = std::env::var("LIBTORCH").unwrap_or_else(|_| format!("{root}/.deps/libtorch/torch"));
    for dir in [format!("{libtorch}/lib"), format!("{libtorch}/../nvidia/cu13/lib")] {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
