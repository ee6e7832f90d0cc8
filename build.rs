//! Links the binary and the tests against the libtorch that torch-sys found (the PyPI torch wheel in the
//! project venv) with an rpath, so `target/release/playfusion` runs without LD_LIBRARY_PATH (tch-rs #787),
//! and generates two tables so that each thing is written once: the node's state enum from the constants of
//! msg/msg/PolicyStatus.msg, and the node parameters' descriptions (`ros2 param describe`) from the doc
//! comments of the config fields they come from.
use std::fmt::Write as _;

fn main() {
    git_commit();
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath={lib}");
        c10d_shim(std::path::Path::new(&lib));
    }
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    node_states("msg/msg/PolicyStatus.msg");
    parameter_docs(&[
        ("src/ros/config.rs", "NodeConfig", ""),
        ("src/control/scheduler.rs", "SchedulerConfig", "scheduler."),
        ("src/control/tracking_monitor.rs", "TrackingConfig", "tracking."),
        ("src/model/completion.rs", "CompletionRule", "completion."),
        ("src/control/workspace.rs", "WorkspaceConfig", "workspace."),
        ("src/control/ready_pose.rs", "ReadyPoseConfig", "ready_pose."),
    ]);
}

/// src/distributed/c10d_shim.cpp (and src/fused_adamw.cpp, util/large_block_cache.cpp, and the model's
/// inference_mode.cpp, serving_kernels.cpp, training_kernels.cpp, prepacked_conv2d.cpp, group_norm_relu.cpp, winograd_conv2d.cpp, tensor_ffi.cpp) against the headers of
/// the torch wheel whose libraries tch links (`<wheel>/torch/include` beside `<wheel>/torch/lib`); c10d
/// and Gloo themselves are in libtorch_cpu. The wheel ships c10d's headers but not Gloo's, which
/// ProcessGroupGloo.hpp includes: those come from Debian's libgloo-dev (bootstrap.sh), used for
/// declarations only (the code is the wheel's).
fn c10d_shim(lib: &std::path::Path) {
    let shims = [
        "src/distributed/c10d_shim.cpp",
        "src/model/inference_mode.cpp",
        "src/model/serving_kernels.cpp",
        "src/model/training_kernels.cpp",
        "src/model/prepacked_conv2d.cpp",
        "src/model/group_norm_relu.cpp",
        "src/model/winograd_conv2d.cpp",
        "src/model/tensor_ffi.cpp",
        "src/fused_adamw.cpp",
        "src/util/large_block_cache.cpp",
    ];
    for shim in shims {
        println!("cargo:rerun-if-changed={shim}");
    }
    println!("cargo:rerun-if-changed=src/model/tensor_ffi.h");
    println!("cargo:rerun-if-changed=src/model/time_major.h");
    println!("cargo:rerun-if-changed=src/model/panel_matrix.h");
    println!("cargo:rerun-if-changed=src/model/panel_block_avx512.h");
    println!("cargo:rerun-if-changed=src/model/fast_mish.h");
    println!("cargo:rerun-if-changed=src/model/cpu_features.h");
    let include = lib.parent().expect("libtorch's lib folder has a parent").join("include");
    cc::Build::new()
        .cpp(true)
        .files(shims)
        .include(&include)
        .include(include.join("torch/csrc/api/include"))
        .define("USE_C10D_GLOO", None)
        .define("_GLIBCXX_USE_CXX11_ABI", "1")
        .flag("-std=c++20")
        .flag("-w")
        .flag("-Wno-psabi")
        .flag("-fopenmp")
        .opt_level(2)
        .compile("playfusion_c10d");
    println!("cargo:rustc-link-lib=dylib=torch_cpu");
    println!("cargo:rustc-link-lib=dylib:+verbatim={}", openmp_runtime(lib));
    println!("cargo:rustc-link-lib=dylib=c10");
}

/// The OpenMP runtime that at::parallel_for in the shims must share with libtorch: a libgomp beside
/// libtorch_cpu.so (the x86-64 wheel's `libgomp.so.1`, which has no `libgomp.so` link for a plain
/// -lgomp), else the system's `libgomp.so.1`.
fn openmp_runtime(lib: &std::path::Path) -> String {
    let bundled = std::fs::read_dir(lib)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|name| name.starts_with("libgomp") && name.contains(".so"))
        .min_by_key(|name| name.len());
    bundled.unwrap_or_else(|| "libgomp.so.1".to_string())
}

/// The `///` lines above each `pub field:` of the named structs -> `PARAMETER_DOCS: &[(name, doc)]`,
/// the parameter name being the prefix and the field (as parameters.rs flattens nested config).
fn parameter_docs(sources: &[(&str, &str, &str)]) {
    let mut table = String::new();
    for (file, name, prefix) in sources {
        println!("cargo:rerun-if-changed={file}");
        let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{file}: {e}"));
        let start = format!("pub struct {name} {{");
        let body = text.split_once(&start).unwrap_or_else(|| panic!("{file}: no `{start}`")).1;
        let mut docs: Vec<&str> = Vec::new();
        for line in body.lines().take_while(|l| !l.starts_with('}')) {
            let line = line.trim();
            if let Some(d) = line.strip_prefix("///") {
                docs.push(d.trim());
            } else if let Some((field, _)) = line.strip_prefix("pub ").and_then(|r| r.split_once(':')) {
                if !docs.is_empty() {
                    writeln!(table, "    ({:?}, {:?}),", format!("{prefix}{field}"), docs.join(" ")).unwrap();
                }
                docs.clear();
            } else if !line.starts_with("#[") {
                docs.clear();
            }
        }
    }
    let code = format!("/// Each node parameter's description: its config field's doc comment (generated by build.rs).\npub const PARAMETER_DOCS: &[(&str, &str)] = &[\n{table}];\n");
    let out = std::path::Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("parameter_docs.rs");
    std::fs::write(out, code).expect("write parameter_docs.rs");
}

/// `uint8 NAME=N` lines (with the comment lines above them as docs) -> `enum NodeState` and its names.
fn node_states(msg: &str) {
    println!("cargo:rerun-if-changed={msg}");
    let text = std::fs::read_to_string(msg).unwrap_or_else(|e| panic!("{msg}: {e}"));
    let (mut variants, mut names, mut docs) = (String::new(), String::new(), Vec::new());
    for line in text.lines() {
        if let Some(c) = line.strip_prefix('#') {
            docs.push(c.trim().to_string());
            continue;
        }
        let Some((name, value)) = line.strip_prefix("uint8 ").and_then(|r| r.split_once('=')) else {
            docs.clear();
            continue;
        };
        let (name, value) = (name.trim(), value.trim());
        let camel: String = name.split('_').map(|w| w[..1].to_string() + &w[1..].to_lowercase()).collect();
        for d in docs.drain(..) {
            writeln!(variants, "    /// {d}").unwrap();
        }
        writeln!(variants, "    {camel} = {value},").unwrap();
        writeln!(names, "            Self::{camel} => \"{name}\",").unwrap();
    }
    let code = format!(
        "/// The node's state, as {msg} numbers and names it (generated by build.rs).\n#[derive(Debug, Clone, Copy, PartialEq, Eq)]\n#[repr(u8)]\npub enum NodeState {{\n{variants}}}\n\nimpl NodeState {{\n    pub fn name(self) -> &'static str {{\n        match self {{\n{names}        }}\n    }}\n}}\n"
    );
    let out = std::path::Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("node_state.rs");
    std::fs::write(out, code).expect("write node_state.rs");
}

/// The commit the binary is built from, for `playfusion --version` ("unknown" outside a git checkout).
fn git_commit() {
    let out = std::process::Command::new("git").args(["rev-parse", "--short=9", "HEAD"]).output();
    let commit = out.ok().filter(|o| o.status.success()).map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    println!("cargo:rustc-env=PLAYFUSION_GIT_COMMIT={}", commit.unwrap_or_else(|| "unknown".into()));
    for path in [".git/HEAD", ".git/refs/heads"] {
        if std::path::Path::new(path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}
