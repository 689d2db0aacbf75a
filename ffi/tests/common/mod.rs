//! Helpers shared by the integration tests that build programs against libites.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// `target/<profile>`, where cargo puts libites.a and libites.so next to the `deps` folder of
/// this test binary. An integration test does not depend on a library without an rlib, so
/// the libraries are (re)built here, once per test binary, with the cargo that runs the tests.
pub fn lib_dir() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let exe = std::env::current_exe().expect("test executable path");
            let dir = exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf();
            let target = dir.parent().expect("the target folder").to_path_buf();
            let profile = dir.file_name().and_then(|s| s.to_str()).expect("profile folder name").to_owned();
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let mut cmd = Command::new(cargo);
            cmd.args(["build", "-p", "ites-ffi", "--lib"]).env("CARGO_TARGET_DIR", &target);
            match profile.as_str() {
                "debug" => {}
                "release" => {
                    cmd.arg("--release");
                }
                other => {
                    cmd.args(["--profile", other]);
                }
            }
            let st = cmd.status().expect("run cargo build -p ites-ffi");
            assert!(st.success(), "cargo build -p ites-ffi failed");
            for f in ["libites.a", "libites.so"] {
                assert!(dir.join(f).exists(), "{} is missing", dir.join(f).display());
            }
            dir
        })
        .clone()
}

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

pub fn out_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ffi-programs");
    std::fs::create_dir_all(&d).expect("create the output folder");
    d
}
