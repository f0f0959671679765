//! Lets this crate's tests find MuJoCo's shared library in the workspace's `.deps/mujoco`
//! (installed by `./scripts/setup.sh`) without `LD_LIBRARY_PATH`.
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}/../.deps/mujoco", env!("CARGO_MANIFEST_DIR"));
}
