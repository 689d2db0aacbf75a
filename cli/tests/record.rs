//! `ites train --record` and `ites replay` / `ites inspect` (docs/recording.md): a recorded
//! run replays identically; one changed input byte is named by its step; a truncated copy
//! replays its complete prefix; the same run gives the same bytes; bad files are clear
//! errors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use ites_record::layout::{Dims, Message, STEP};

fn ites() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ites"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ites-cli-rec-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn record(dir: &Path, name: &str) -> PathBuf {
    let file = dir.join(name);
    let out = ites()
        .args(["train", "--env", "HazardReach", "--steps", "3000", "--seed", "1", "--quiet", "--record"])
        .arg(&file)
        .arg("--out")
        .arg(dir.join(format!("{name}.out")))
        .output()
        .unwrap();
    assert!(out.status.success(), "train failed: {}", String::from_utf8_lossy(&out.stderr));
    file
}

/// The recording of the run, made once for the tests of this binary.
fn recording() -> &'static (PathBuf, Vec<u8>) {
    static R: OnceLock<(PathBuf, Vec<u8>)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = scratch("main");
        let f = record(&dir, "run.mcap");
        let bytes = std::fs::read(&f).unwrap();
        (f, bytes)
    })
}

fn run(args: &[&str], file: &Path) -> (i32, String, String) {
    let Output { status, stdout, stderr } = ites().args(args).arg(file).output().unwrap();
    let (o, e) =
        (String::from_utf8_lossy(&stdout).into_owned(), String::from_utf8_lossy(&stderr).into_owned());
    assert!(!e.contains("panicked"), "a panic: {e}");
    (status.code().expect("exited"), o, e)
}

#[test]
fn a_recorded_run_replays_identically_and_inspects() {
    let (file, bytes) = recording();
    let (code, out, err) = run(&["replay"], file);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("identical: "), "{out}");
    assert!(!out.contains("truncated"), "{out}");
    let steps: u64 = out["identical: ".len()..].split(' ').next().unwrap().parse().unwrap();
    assert!(steps >= 3000, "{out}");

    let (code, again, err) = run(&["replay", "--resimulate"], file);
    assert_eq!(code, 0, "{again}{err}");
    assert!(
        again.starts_with(out.trim_end()) && again.contains("(environment HazardReach v1 re-simulated)"),
        "{again}"
    );

    let (code, out, err) = run(&["inspect"], file);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("ites.step.v1") && out.contains("state: complete"), "{out}");
    for topic in ["/ites/step", "/ites/update", "/ites/scene", "/ites/log"] {
        assert!(out.contains(topic), "{topic}: {out}");
    }
    assert!(out.contains(&format!("({} bytes)", bytes.len())), "{out}");
    let rec = ites_record::read(bytes).unwrap();
    assert!(out.contains(&format!("{:016x}", rec.config.text_hash())), "{out}");
    println!("3000-step HazardReach recording: {} bytes", bytes.len());
}

#[test]
fn the_same_run_recorded_twice_gives_the_same_bytes() {
    let (_, bytes) = recording();
    let dir = scratch("twice");
    let again = std::fs::read(record(&dir, "again.mcap")).unwrap();
    assert!(again == *bytes, "the two recordings differ");
}

#[test]
fn one_changed_input_byte_is_named_by_its_step() {
    let (_, bytes) = recording();
    let rec = ites_record::read(bytes).unwrap();
    // A training step well into learning whose next subgoal is the transition
    // ag + sg − ag' (no subgoal proposed after it), with a next achieved goal away from 0:
    // changing that input changes an output of the same step.
    let msgs = &rec.messages;
    let k = (0..msgs.len() - 1)
        .find_map(|i| match (&msgs[i].1, &msgs[i + 1].1) {
            (Message::Step(k, s), Message::Step(_, s2))
                if *k >= 2000 && !s.done && !s2.new_subgoal && s.next_achieved_goal[0].abs() > 0.01 =>
            {
                Some(*k)
            }
            _ => None,
        })
        .expect("such a step");
    let mut pat = b"STEP".to_vec();
    pat.extend_from_slice(&k.to_le_bytes());
    let at = bytes.windows(pat.len()).position(|w| w == pat).expect("the step's message in the file");
    assert_eq!(bytes.windows(pat.len()).filter(|w| *w == pat).count(), 1);
    let field = Dims::of(&rec.config.task).offset(STEP, "next_achieved_goal").unwrap();
    let mut bad = bytes.clone();
    // Byte 2 of the little-endian f32: a mantissa bit, the value stays finite.
    bad[at + field + 2] ^= 0x01;
    let dir = scratch("flip");
    let f = dir.join("flipped.mcap");
    std::fs::write(&f, &bad).unwrap();
    let (code, out, _) = run(&["replay"], &f);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains(&format!("differs at step {k} ")), "step {k}: {out}");
    assert!(out.contains("recorded") && out.contains("replayed"), "{out}");
}

#[test]
fn resimulation_names_the_environment_output_that_differs() {
    let (_, bytes) = recording();
    let rec = ites_record::read(bytes).unwrap();
    // A step of an evaluation episode late in the file: a changed reward does not change
    // what the agent does (evaluation episodes train nothing), only the environment's
    // outputs disagree.
    let k = rec
        .messages
        .iter()
        .rev()
        .find_map(|(_, m)| match m {
            Message::Step(k, s) if s.reward != 0.0 && *k > 5000 => Some(*k),
            _ => None,
        })
        .expect("a step with a reward");
    let mut pat = b"STEP".to_vec();
    pat.extend_from_slice(&k.to_le_bytes());
    let at = bytes.windows(pat.len()).position(|w| w == pat).unwrap();
    let field = Dims::of(&rec.config.task).offset(STEP, "reward").unwrap();
    let mut bad = bytes.clone();
    bad[at + field] ^= 0x01;
    let dir = scratch("resim");
    let f = dir.join("reward.mcap");
    std::fs::write(&f, &bad).unwrap();
    let (code, out, _) = run(&["replay", "--resimulate"], &f);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains(&format!("differs at step {k} ")) && out.contains("environment reward"), "{out}");
}

#[test]
fn a_resumed_run_records_from_its_checkpoint() {
    let dir = scratch("resume");
    let run_dir = dir.join("run");
    let first = ites()
        .args(["train", "--env", "HazardReach", "--steps", "1500", "--seed", "4", "--quiet", "--out"])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let file = dir.join("resumed.mcap");
    let second = ites()
        .args(["train", "--steps", "3000", "--quiet", "--resume"])
        .arg(&run_dir)
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    assert!(second.status.success(), "{}", String::from_utf8_lossy(&second.stderr));
    let rec = ites_record::read_file(&file).unwrap();
    assert!(rec.start.is_some() && rec.metadata["start"] == ites_record::START_ATTACHMENT);
    for args in [&["replay"][..], &["replay", "--resimulate"]] {
        let (code, out, err) = run(args, &file);
        assert_eq!(code, 0, "{args:?}: {out}{err}");
        assert!(out.starts_with("identical: "), "{out}");
    }
    // The recording starts where the checkpoint left off: its first step is not step 1.
    let first_total = rec.messages.iter().find_map(|(_, m)| match m {
        Message::Step(_, s) => Some(s.total_steps),
        _ => None,
    });
    assert!(first_total.unwrap() > 1000, "{first_total:?}");
}

#[test]
fn a_run_killed_mid_way_leaves_a_file_that_replays_its_complete_episodes() {
    let dir = scratch("kill");
    let file = dir.join("killed.mcap");
    let mut child = ites()
        .args(["train", "--env", "HazardReach", "--steps", "1000000", "--seed", "2", "--quiet", "--record"])
        .arg(&file)
        .arg("--out")
        .arg(dir.join("out"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a few episodes (the file grows at every episode end), then SIGKILL.
    let t0 = std::time::Instant::now();
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < 200_000 {
        assert!(t0.elapsed().as_secs() < 120, "the recording does not grow");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (code, out, err) = run(&["replay"], &file);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("truncated") && out.contains("identical: "), "{out}");
    let (code, out, _) = run(&["inspect"], &file);
    assert_eq!(code, 0);
    assert!(out.contains("state: truncated"), "{out}");
}

#[test]
fn a_truncated_copy_replays_its_complete_prefix() {
    let (_, bytes) = recording();
    let dir = scratch("trunc");
    for frac in [2, 3] {
        let f = dir.join(format!("trunc{frac}.mcap"));
        std::fs::write(&f, &bytes[..bytes.len() * (frac - 1) / frac]).unwrap();
        let (code, out, err) = run(&["replay"], &f);
        assert_eq!(code, 0, "{out}{err}");
        assert!(out.contains("truncated") && out.contains("identical: "), "{out}");
        let (code, out, _) = run(&["inspect"], &f);
        assert_eq!(code, 0);
        assert!(out.contains("state: truncated"), "{out}");
    }
}

fn foreign(profile: &str, meta: Option<BTreeMap<String, String>>) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .profile(profile)
        .compression(None)
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    if let Some(m) = meta {
        w.write_metadata(&mcap::records::Metadata { name: "ites".into(), metadata: m }).unwrap();
    }
    let ch = w.add_channel(0, "/other", "json", &BTreeMap::new()).unwrap();
    let h = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 0, publish_time: 0 };
    w.write_to_known_channel(&h, b"{}").unwrap();
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn bad_files_are_clear_errors() {
    let (_, bytes) = recording();
    let dir = scratch("bad");
    let rec = ites_record::read(bytes).unwrap();
    let mut other_version = rec.metadata.clone();
    other_version.insert("format_version".into(), "2".into());
    let mut other_kernel = rec.metadata.clone();
    other_kernel.insert("kernel_version".into(), "0.0.0-other".into());
    // The configuration text with a changed character: its hash no longer matches (or it
    // no longer parses).
    let mut bad_config = bytes.clone();
    let text = rec.metadata["config"].as_bytes();
    let at = bytes.windows(text.len()).position(|w| w == text).unwrap() + text.len() / 2;
    bad_config[at] = if bad_config[at] == b'7' { b'8' } else { b'7' };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty", Vec::new(), "empty"),
        ("text", b"hello, this is not a recording".to_vec(), "not a readable MCAP"),
        ("header only", bytes[..20].to_vec(), "MCAP"),
        ("foreign", foreign("", None), "not an ites recording"),
        ("foreign ites profile", foreign("ites", None), "not an ites recording"),
        ("format version", foreign("ites", Some(other_version)), "format version 2"),
        ("kernel version", foreign("ites", Some(other_kernel)), "kernel 0.0.0-other"),
        ("config", bad_config, "configuration"),
    ];
    for (name, data, says) in cases {
        let f = dir.join(format!("{}.mcap", name.replace(' ', "-")));
        std::fs::write(&f, &data).unwrap();
        for cmd in ["replay", "inspect"] {
            let (code, out, err) = run(&[cmd], &f);
            assert_eq!(code, 1, "{cmd} {name}: {out}{err}");
            assert!(err.contains(says), "{cmd} {name}: expected {says:?} in {err:?}");
        }
    }
}
