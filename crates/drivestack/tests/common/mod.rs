//! Helpers shared by the command-line tests: run the built binary, and require success.

#![allow(dead_code)]

use std::process::{Command, Output};

/// Runs `drivestack` with `args`.
pub fn drivestack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drivestack")).args(args).output().expect("the binary runs")
}

/// Runs `drivestack` with `args`, fails the test with both streams unless it succeeds, and returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = drivestack(args);
    assert!(
        out.status.success(),
        "drivestack {args:?} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
