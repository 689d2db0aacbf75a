//! `recording`: arbitrary and mutated bytes into the readers of recordings (MCAP).
//!
//! The first byte chooses the mode: bit 0 clear, the rest of the input is the file as it is;
//! bit 0 set, a real recording (of the bank's tiny-preset agents: a fresh one, and one that
//! starts from a checkpoint, chosen by the input) is mutated by input-driven edits (bytes set,
//! bits flipped, 8-byte words overwritten, truncation, insertion, a span copied over another),
//! half the time inside the binary channel's messages.
//!
//! Readers: `ites_record::read` and, for what it accepts, `ites_record::replay` (the
//! configuration is the recording's: it is replayed when its memory is within
//! [`MEMORY_CAP`]). Properties:
//! - no panic: an error or a valid result;
//! - a recording that reads has a valid configuration, dimensions that match it, and a
//!   complete prefix that ends with an episode end;
//! - an unmutated recording replays identically, and a mutated one either replays (identical
//!   or with a named difference) or is an error naming the problem;
//! - no allocation sized by an unchecked length field (libFuzzer's malloc limit catches one).

use std::io::Cursor;
use std::sync::OnceLock;

use arbitrary::{Result, Unstructured};
use ites_record::Recorder;
use kernel::ites::{Agent, Algo};

use crate::common::{MEMORY_CAP, tiny_config, train, train_with};

/// Recordings made once per process: (bytes, byte ranges of the binary channel's messages).
fn recordings() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        let mut out = Vec::new();
        for (algo, seed, before, episodes) in [(Algo::Ites, 1, 0, 4), (Algo::Td3Lag, 2, 3, 2)] {
            let mut a = Agent::new(&tiny_config(algo), seed).expect("a tiny agent");
            train(&mut a, before, seed);
            let start = (before > 0).then(|| a.save_checkpoint(&[]).expect("a checkpoint"));
            let mut rec = Recorder::new_from(Cursor::new(Vec::new()), &mut a, "fuzz", "1", start.as_deref())
                .expect("a recorder");
            train_with(&mut a, episodes, seed + 10, &mut rec);
            out.push(rec.finish().expect("finish").into_inner());
        }
        out
    })
}

/// Offsets of the binary channel's message tags in `b` (where mutations hurt most).
fn message_offsets(b: &[u8]) -> Vec<usize> {
    let mut v = Vec::new();
    for tag in [b"BEGN", b"STEP", b"UPDT", b"EPND"] {
        v.extend(b.windows(4).enumerate().filter(|(_, w)| w == tag).map(|(i, _)| i));
    }
    v.sort_unstable();
    v
}

fn offset(u: &mut Unstructured<'_>, len: usize, hot: &[usize]) -> Result<usize> {
    if len == 0 {
        return Ok(0);
    }
    if !hot.is_empty() && u.arbitrary()? {
        let base = hot[u.choose_index(hot.len())?];
        return Ok((base + u.int_in_range(0..=160)?).min(len - 1));
    }
    u.int_in_range(0..=len - 1)
}

fn mutate(u: &mut Unstructured<'_>, b: &mut Vec<u8>, hot: &[usize]) -> Result<()> {
    match u.int_in_range(0u8..=5)? {
        0 => {
            let at = offset(u, b.len(), hot)?;
            if let Some(x) = b.get_mut(at) {
                *x = u.arbitrary()?;
            }
        }
        1 => {
            let at = offset(u, b.len(), hot)?;
            if let Some(x) = b.get_mut(at) {
                *x ^= 1 << u.int_in_range(0..=7)?;
            }
        }
        2 => {
            let at = offset(u, b.len(), hot)?;
            let w: u64 = *u.choose(&[0, 1, 0xFFFF_FFFF, u64::MAX, 1 << 40, 0x7FC0_0000])?;
            for (i, x) in w.to_le_bytes().iter().enumerate() {
                if let Some(y) = b.get_mut(at + i) {
                    *y = *x;
                }
            }
        }
        3 => {
            let at = offset(u, b.len(), hot)?;
            b.truncate(at);
        }
        4 => {
            let at = offset(u, b.len(), hot)?;
            let n = u.int_in_range(1..=16)?;
            let ins: Vec<u8> = (0..n).map(|_| u.arbitrary()).collect::<Result<_>>()?;
            b.splice(at..at, ins);
        }
        _ => {
            let (from, to) = (offset(u, b.len(), hot)?, offset(u, b.len(), hot)?);
            let n = u.int_in_range(1..=64)?.min(b.len() - from.max(to));
            let span = b[from..from + n].to_vec();
            b[to..to + n].copy_from_slice(&span);
        }
    }
    Ok(())
}

fn check(bytes: &[u8], pristine: bool) {
    let rec = match ites_record::read(bytes) {
        Ok(r) => r,
        Err(e) => {
            assert!(!pristine, "an unmutated recording does not read: {e}");
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    rec.config.validate().expect("a recording's configuration that reads is valid");
    assert_eq!(rec.dims, ites_record::layout::Dims::of(&rec.config.task));
    let n = rec.complete_prefix();
    assert!(n == 0 || matches!(rec.messages[n - 1].1, ites_record::layout::Message::End(_)));
    if Agent::memory_bytes(&rec.config) > MEMORY_CAP {
        return;
    }
    match ites_record::replay(&rec) {
        Ok(r) => {
            if pristine {
                assert_eq!(r.difference, None, "an unmutated recording replays identically");
                assert_eq!(r.truncated, None);
            }
            if let Some(d) = r.difference {
                assert!(!d.field.is_empty() && !d.at.is_empty());
            }
        }
        Err(e) => assert!(!pristine, "an unmutated recording does not replay: {e}"),
    }
}

/// The target.
pub fn recording(data: &[u8]) {
    let _ = run(data);
}

fn run(data: &[u8]) -> Result<()> {
    let (file, pristine) = file_of(data)?;
    check(&file, pristine);
    Ok(())
}

/// The file an input stands for, and whether it is an unmutated recording: the input's
/// bytes after the mode byte (bit 0 clear), or a real recording with the input's edits.
/// (A regression input found in mutation mode can be kept as the file itself, in raw mode, so
/// that it does not depend on the recordings the targets make.)
pub fn file_of(data: &[u8]) -> Result<(Vec<u8>, bool)> {
    let Some((&mode, rest)) = data.split_first() else {
        return Ok((Vec::new(), false));
    };
    if mode & 1 == 0 {
        return Ok((rest.to_vec(), false));
    }
    let mut u = Unstructured::new(rest);
    let files = recordings();
    let mut b = files[u.choose_index(files.len())?].clone();
    let hot = message_offsets(&b);
    let edits = u.int_in_range(0..=4)?;
    for _ in 0..edits {
        mutate(&mut u, &mut b, &hot)?;
    }
    Ok((b, edits == 0))
}
