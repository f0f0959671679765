//! Checks that MuJoCo's shared library is installed (feature `mujoco`) and lets this crate's tests
//! find it in the workspace's `.deps/mujoco` without `LD_LIBRARY_PATH`.
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    let dir = format!("{}/../.deps/mujoco", env!("CARGO_MANIFEST_DIR"));
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        println!("cargo::rerun-if-changed={dir}/libmujoco.so");
        if !std::path::Path::new(&dir).join("libmujoco.so.3.17.0").is_file() {
            panic!(
                "MuJoCo 3.17.0 is not installed in {dir}: run ./scripts/setup.sh from the repository root \
                 (it fetches the library from the PyPI wheel mujoco==3.17.0), then build again"
            );
        }
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
}
