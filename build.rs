//! Links the binary and the tests against the libtorch that torch-sys found (the PyPI torch wheel in the
//! project venv) with an rpath, so `target/release/playfusion` runs without LD_LIBRARY_PATH (tch-rs #787).
fn main() {
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath={lib}");
    }
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
}
