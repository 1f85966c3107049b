//! What the binary's end-to-end tests share: the shipped model, and running a subcommand on it.

use std::path::PathBuf;
use std::process::Command;

/// `models/default`.
pub fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/default")
}

/// `facepilot ARGS…`: whether it succeeded, its stdout, its stderr.
#[allow(dead_code)] // each test binary uses what it needs of this module
pub fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_facepilot")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `facepilot SUBCOMMAND --model models/default ARGS…`, as [`run`].
#[allow(dead_code)]
pub fn run_on_shipped_model(subcommand: &str, args: &[&str]) -> (bool, String, String) {
    let model = model_dir();
    run(&[&[subcommand, "--model", model.to_str().unwrap()], args].concat())
}
