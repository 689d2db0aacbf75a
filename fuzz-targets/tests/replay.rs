//! Replays every committed input of `fuzz/corpus/<target>/` and `fuzz/regressions/<target>/`
//! through the same target code libFuzzer runs (decoded the same way), so the corpus and
//! every fixed crash stay covered on stable without a fuzzer.

use std::path::Path;

fn replay(target: &str, run: fn(&[u8])) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
    let mut n = 0;
    for dir in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir).join(target)) else { continue };
        let mut files: Vec<_> = entries.map(|e| e.expect("a directory entry").path()).collect();
        files.sort();
        for f in files.iter().filter(|f| f.is_file()) {
            let data = std::fs::read(f).expect("a readable input");
            let r = std::panic::catch_unwind(|| run(&data));
            assert!(r.is_ok(), "{target}: {} fails", f.display());
            n += 1;
        }
    }
    assert!(n > 0, "{target}: no committed inputs under fuzz/corpus or fuzz/regressions");
}

#[test]
fn safety() {
    replay("safety", ites_fuzz_targets::safety);
}

#[test]
fn abi() {
    replay("abi", ites_fuzz_targets::abi);
}

#[test]
fn config() {
    replay("config", ites_fuzz_targets::config);
}

#[test]
fn env_step() {
    replay("env_step", ites_fuzz_targets::env_step);
}

#[test]
fn checkpoint() {
    replay("checkpoint", ites_fuzz_targets::checkpoint);
}

#[test]
fn recording() {
    replay("recording", ites_fuzz_targets::recording);
}

/// Every target survives the empty input and a few fixed pseudo-random ones.
#[test]
fn smoke() {
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    for (name, run) in ites_fuzz_targets::TARGETS {
        run(&[]);
        for len in [1usize, 7, 64, 300] {
            let data: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            let r = std::panic::catch_unwind(|| run(&data));
            assert!(r.is_ok(), "{name} fails on {data:?}");
        }
    }
}
