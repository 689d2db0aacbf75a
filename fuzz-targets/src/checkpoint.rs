//! `checkpoint`: arbitrary and mutated bytes into every reader of checkpoint and policy files.
//!
//! The first byte chooses the mode: bit 0 clear, the rest of the input is the file as it is;
//! bit 0 set, a real file (a checkpoint or policy of the bank's tiny-preset agents, chosen by
//! the input) is mutated by input-driven edits (bytes set, bits flipped, integers of the
//! header and section table overwritten, truncation, insertion, a `key = value` of the CONF
//! text rewritten). Bit 1 set recomputes every section CRC and the header CRC afterwards, and
//! bit 2 the configuration hash of the header from the (edited) CONF text, so that the
//! section parsers behind the CRC checks are reached.
//!
//! Readers: `checkpoint::parse` (and the file's sections, configuration and kind),
//! `Agent::file_config`, `Agent::from_checkpoint`, `Agent::from_policy`,
//! `Agent::load_checkpoint` and their C functions (`ites_checkpoint_memory_size`,
//! `ites_policy_memory_size`, `ites_agent_create_from_checkpoint[_in]`,
//! `ites_agent_create_from_policy`, `ites_agent_load_checkpoint`). Properties:
//! - no panic (no `ITES_PANIC`), an error or a valid result;
//! - a configuration read from a file is valid;
//! - `load_checkpoint` that fails leaves the agent as it was (its checkpoint bytes are equal
//!   before and after, in Rust and through the C ABI); one that succeeds leaves an agent
//!   whose own checkpoint loads again;
//! - an agent made from a file saves and answers (checkpoint, policy, digest);
//! - no allocation sized by an unchecked length field: the readers write into buffers sized
//!   from the (validated) configuration; an agent whose configuration needs more than
//!   [`MEMORY_CAP`] is not created by the target (a valid request for a big agent), and
//!   libFuzzer's malloc limit (the RSS limit, 2 GiB) catches any single larger allocation.

use arbitrary::{Result, Unstructured};
use ffi::ites_status::*;
use kernel::ites::checkpoint::{self, ENTRY_BYTES, HEADER_BYTES, Kind, MAX_SECTIONS};
use kernel::ites::{Agent, Config};
use kernel::math::persist::{crc32, crc32_continue};

use crate::common::{MEMORY_CAP, checkpoints, policies, resaved};

const WORDS: [u64; 10] = [0, 1, 2, 31, 32, 33, 64, 0xFFFF_FFFF, u64::MAX, 1 << 40];

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// An offset into `len` bytes, half the time inside the header and section table.
fn offset(u: &mut Unstructured<'_>, len: usize) -> Result<usize> {
    if len == 0 {
        return Ok(0);
    }
    let head = len.min(HEADER_BYTES + ENTRY_BYTES * 12);
    Ok(if u.arbitrary()? { u.int_in_range(0..=head - 1)? } else { u.int_in_range(0..=len - 1)? })
}

/// The byte range of section `tag` per the table (unchecked), if it lies in the file.
fn section_range(b: &[u8], tag: &[u8; 4]) -> Option<(usize, usize)> {
    if b.len() < HEADER_BYTES {
        return None;
    }
    let n = (u32_at(b, 24) as usize).min(MAX_SECTIONS);
    (0..n).find_map(|i| {
        let e = HEADER_BYTES + ENTRY_BYTES * i;
        if e + ENTRY_BYTES > b.len() || &b[e..e + 4] != tag {
            return None;
        }
        let (off, len) = (u64_at(b, e + 8) as usize, u64_at(b, e + 16) as usize);
        (off.checked_add(len)? <= b.len()).then_some((off, off + len))
    })
}

fn mutate(u: &mut Unstructured<'_>, b: &mut Vec<u8>) -> Result<()> {
    match u.int_in_range(0u8..=6)? {
        0 => {
            let at = offset(u, b.len())?;
            if let Some(x) = b.get_mut(at) {
                *x = u.arbitrary()?;
            }
        }
        1 => {
            let at = offset(u, b.len())?;
            if let Some(x) = b.get_mut(at) {
                *x ^= 1 << u.int_in_range(0..=7)?;
            }
        }
        2 => {
            let at = offset(u, b.len() + 1)?;
            b.truncate(at);
        }
        3 => {
            // An integer of the header or the section table.
            let at = offset(u, b.len())?;
            let w = if u.arbitrary()? { WORDS[u.choose_index(WORDS.len())?] } else { b.len() as u64 };
            let bytes = w.to_le_bytes();
            let n = if u.arbitrary()? { 4 } else { 8 };
            for (i, &x) in bytes[..n].iter().enumerate() {
                if let Some(y) = b.get_mut(at + i) {
                    *y = x;
                }
            }
        }
        4 => {
            let at = offset(u, b.len() + 1)?.min(b.len());
            let n = u.int_in_range(1..=16)?;
            let ins: Vec<u8> = (0..n).map(|_| u.arbitrary()).collect::<Result<_>>()?;
            b.splice(at..at, ins);
        }
        5 => {
            // Rewrite the value of one `key = value` line of the CONF text (in place: the
            // section's length in the table is fixed up).
            let Some((start, end)) = section_range(b, b"CONF") else { return Ok(()) };
            let Ok(text) = core::str::from_utf8(&b[start..end]) else { return Ok(()) };
            let lines: Vec<&str> = text.lines().collect();
            if lines.is_empty() {
                return Ok(());
            }
            let k = u.choose_index(lines.len())?;
            let mut out = String::new();
            for (i, l) in lines.iter().enumerate() {
                if i == k {
                    let key = l.split_once('=').map_or(*l, |(k, _)| k.trim_end());
                    let v: String = match u.int_in_range(0u8..=3)? {
                        0 => u.arbitrary::<u64>()?.to_string(),
                        1 => u.int_in_range(0u32..=70_000)?.to_string(),
                        2 => format!("{:e}", f64::from_bits(u.arbitrary()?)),
                        _ => u.arbitrary::<&str>()?.to_string(),
                    };
                    out.push_str(&format!("{key} = {v}\n"));
                } else {
                    out.push_str(l);
                    out.push('\n');
                }
            }
            let delta = out.len() as i64 - (end - start) as i64;
            b.splice(start..end, out.into_bytes());
            // Move the length of CONF and the offsets of the sections after it.
            let n = (u32_at(b, 24) as usize).min(MAX_SECTIONS);
            for i in 0..n {
                let e = HEADER_BYTES + ENTRY_BYTES * i;
                if e + ENTRY_BYTES > b.len() {
                    break;
                }
                let (off, len) = (u64_at(b, e + 8), u64_at(b, e + 16));
                if off as usize == start {
                    b[e + 16..e + 24].copy_from_slice(&((len as i64 + delta) as u64).to_le_bytes());
                } else if off as usize > start {
                    b[e + 8..e + 16].copy_from_slice(&((off as i64 + delta) as u64).to_le_bytes());
                }
            }
        }
        _ => {
            // Swap two section-table entries.
            if b.len() >= HEADER_BYTES + 2 * ENTRY_BYTES {
                let n = (u32_at(b, 24) as usize).clamp(2, MAX_SECTIONS);
                let (i, j) = (u.int_in_range(0..=n - 1)?, u.int_in_range(0..=n - 1)?);
                let (ei, ej) = (HEADER_BYTES + ENTRY_BYTES * i, HEADER_BYTES + ENTRY_BYTES * j);
                if ei.max(ej) + ENTRY_BYTES <= b.len() && i != j {
                    let (x, y) = (b[ei..ei + ENTRY_BYTES].to_vec(), b[ej..ej + ENTRY_BYTES].to_vec());
                    b[ei..ei + ENTRY_BYTES].copy_from_slice(&y);
                    b[ej..ej + ENTRY_BYTES].copy_from_slice(&x);
                }
            }
        }
    }
    Ok(())
}

/// Recomputes the configuration hash (`hash`), every section CRC and the header CRC.
fn fix(b: &mut [u8], hash: bool) {
    if b.len() < HEADER_BYTES {
        return;
    }
    if hash
        && let Some((s, e)) = section_range(b, b"CONF")
        && let Ok(text) = core::str::from_utf8(&b[s..e])
        && let Ok(cfg) = Config::from_text(text)
    {
        b[16..24].copy_from_slice(&cfg.text_hash().to_le_bytes());
    }
    let n = (u32_at(b, 24) as usize).min(MAX_SECTIONS);
    let table_end = HEADER_BYTES + ENTRY_BYTES * n;
    if b.len() < table_end {
        return;
    }
    for i in 0..n {
        let e = HEADER_BYTES + ENTRY_BYTES * i;
        let (off, len) = (u64_at(b, e + 8) as usize, u64_at(b, e + 16) as usize);
        if let Some(end) = off.checked_add(len).filter(|&end| end <= b.len()) {
            let crc = crc32(&b[off..end]);
            b[e + 4..e + 8].copy_from_slice(&crc.to_le_bytes());
        }
    }
    b[60..64].copy_from_slice(&[0; 4]);
    let crc = crc32_continue(crc32(&b[..56]), &b[HEADER_BYTES..table_end]);
    b[56..60].copy_from_slice(&crc.to_le_bytes());
}

/// The libFuzzer entry point of `checkpoint` (also replayed by the tests).
pub fn checkpoint(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else { return };
    let _ = run(mode, &mut Unstructured::new(rest), rest);
}

fn run(mode: u8, u: &mut Unstructured<'_>, rest: &[u8]) -> Result<()> {
    let (ckpts, pols) = (checkpoints(), policies());
    let mut base = u.choose_index(ckpts.len())?;
    let mut bytes = if mode & 1 == 0 {
        rest.to_vec()
    } else {
        let policy = u.arbitrary::<bool>()?;
        let mut b = if policy { pols[base].clone() } else { ckpts[base].clone() };
        for _ in 0..u.int_in_range(1..=6)? {
            mutate(u, &mut b)?;
        }
        b
    };
    if mode & 1 == 0 {
        base = usize::from(mode >> 3) % ckpts.len();
    }
    if mode & 2 != 0 {
        fix(&mut bytes, mode & 4 != 0);
    }
    read(&bytes, &ckpts[base], &resaved()[base]);
    Ok(())
}

fn read(bytes: &[u8], target_file: &[u8], before: &[u8]) {
    // The parser and what a parsed file offers.
    if let Ok(f) = checkpoint::parse(bytes) {
        for t in f.tags() {
            let s = f.section(t).expect("a listed section");
            let at = s.as_ptr() as usize - bytes.as_ptr() as usize;
            assert!(at + s.len() <= bytes.len());
        }
        if let Ok(c) = f.config() {
            c.validate().expect("a configuration read from a file is valid");
        }
        let _ = f.expect(Kind::Checkpoint);
    }

    // How big an agent the file asks for: the target creates none over the cap.
    let small = match Agent::file_config(bytes) {
        Ok((kind, cfg)) => {
            cfg.validate().expect("a configuration read from a file is valid");
            let need = match kind {
                Kind::Checkpoint => Agent::memory_bytes(&cfg),
                Kind::Policy => Agent::policy_memory_bytes(&cfg),
            };
            need <= MEMORY_CAP
        }
        Err(_) => true,
    };

    if small {
        if let Ok(a) = Agent::from_checkpoint(bytes) {
            let again = a.save_checkpoint(&[]).expect("save_checkpoint");
            Agent::from_checkpoint(&again).expect("an agent's own checkpoint loads");
            let _ = a.save_policy().expect("save_policy");
            let _ = a.digest();
        }
        if let Ok(a) = Agent::from_policy(bytes) {
            assert!(a.is_policy());
            let p = a.save_policy().expect("save_policy");
            Agent::from_policy(&p).expect("an agent's own policy loads");
        }
    }

    // load_checkpoint into a live agent: all or nothing.
    // (`before`: what the agent saves before the load, the same for every agent made from
    // the file, saved once per process.)
    let mut target = Agent::from_checkpoint(target_file).expect("a bank checkpoint");
    match target.load_checkpoint(bytes) {
        Err(_) => {
            let after = target.save_checkpoint(&[]).expect("save_checkpoint");
            assert!(after == before, "a failed load_checkpoint changed the agent");
        }
        Ok(()) => {
            let after = target.save_checkpoint(&[]).expect("save_checkpoint");
            target.load_checkpoint(&after).expect("an agent's own checkpoint loads");
        }
    }

    c_readers(bytes, target_file, before, small);
}

fn c_readers(bytes: &[u8], target_file: &[u8], before: &[u8], small: bool) {
    let (p, n) = (bytes.as_ptr().cast(), bytes.len());
    let mut size = 0usize;
    // SAFETY: a readable buffer of `n` bytes and a writable size_t.
    let s = unsafe { ffi::ites_checkpoint_memory_size(p, n, &mut size) };
    assert!(s != ITES_PANIC);
    // SAFETY: as above.
    let s2 = unsafe { ffi::ites_policy_memory_size(p, n, &mut size) };
    assert!(s2 != ITES_PANIC);
    if small {
        let mut h: *mut ffi::ites_agent = core::ptr::null_mut();
        // SAFETY: a readable buffer and a writable handle pointer; a made handle is freed once.
        unsafe {
            let s = ffi::ites_agent_create_from_checkpoint(p, n, &mut h);
            assert!(s != ITES_PANIC);
            if s == ITES_OK {
                ffi::ites_agent_free(h);
            }
            let s = ffi::ites_agent_create_from_policy(p, n, &mut h);
            assert!(s != ITES_PANIC);
            if s == ITES_OK {
                ffi::ites_agent_free(h);
            }
        }
    }
    let mut h: *mut ffi::ites_agent = core::ptr::null_mut();
    // SAFETY: readable buffers, a writable handle pointer, a live handle freed once.
    unsafe {
        let s =
            ffi::ites_agent_create_from_checkpoint(target_file.as_ptr().cast(), target_file.len(), &mut h);
        assert_eq!(s, ITES_OK);
        let s = ffi::ites_agent_load_checkpoint(h, p, n);
        assert!(s != ITES_PANIC);
        if s != ITES_OK {
            let mut len = 0usize;
            assert_eq!(ffi::ites_agent_save_checkpoint(h, core::ptr::null_mut(), 0, &mut len), ITES_OK);
            let mut after = vec![0u8; len];
            assert_eq!(ffi::ites_agent_save_checkpoint(h, after.as_mut_ptr().cast(), len, &mut len), ITES_OK);
            assert!(after == before, "a failed ites_agent_load_checkpoint changed the agent");
        }
        ffi::ites_agent_free(h);
    }
}
