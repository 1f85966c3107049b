//! What the binary's end-to-end tests share: the shipped model, and running a subcommand on it.

use std::path::PathBuf;
use std::process::Command;

/// `models/default`.
pub fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/default")
}

/// `facepilot SUBCOMMAND --model models/default ARGS…`: whether it succeeded, its stdout, its stderr.
pub fn run_on_shipped_model(subcommand: &str, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .arg(subcommand)
        .arg("--model")
        .arg(model_dir())
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
