//! What the CLI tests of wrong loop closures share: the binary, the bundled data, a scratch
//! directory, running the binary and reading its stderr.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The `cplsync` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

/// A bundled dataset, `data/NAME`.
pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

/// A fresh, empty scratch directory named by `tag` and the process id.
pub fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary with `args` and returns its output.
pub fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = bin();
    for a in args {
        c.arg(a);
    }
    c.output().unwrap()
}

/// The standard error of `out` as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}
