//! The checkpoint file format (`docs/checkpoints.md`): a fixed header, a section table, and
//! sections of exact little-endian bits, each with its CRC-32.
//!
//! ```text
//! 0   magic "ITESCKPT"            8 bytes
//! 8   format major, minor         u16, u16
//! 12  kind                        u32 (1 checkpoint, 2 policy)
//! 16  configuration hash          u64 (FNV-1a of the CONF section's text)
//! 24  section count               u32
//! 28  reserved                    u32 (0)
//! 32  kernel version              24 bytes, ASCII, zero-padded
//! 56  header CRC-32               u32, of bytes 0..56 and the section table
//! 60  reserved                    u32 (0)
//! 64  section table               per section: tag [u8; 4], CRC-32 u32, offset u64, length u64
//! …   sections                    at their offsets, in table order, back to back
//! ```
//!
//! Readers refuse another major version, a bad CRC, a section outside the file or a file that
//! ends early, before anything is loaded. Writing goes through [`write_atomic`]: a temporary
//! file in the same folder, flushed to disk, renamed over the target, and the folder synced.

use std::io::Write as _;
use std::path::Path;

use super::config::Config;
use super::error::{CheckpointErrorKind as K, Error};
use crate::math::persist::{Writer, crc32, crc32_continue};

pub const MAGIC: [u8; 8] = *b"ITESCKPT";
pub const FORMAT_MAJOR: u16 = 1;
pub const FORMAT_MINOR: u16 = 0;
/// The bytes before the section table.
pub const HEADER_BYTES: usize = 64;
/// The bytes of one section-table entry.
pub const ENTRY_BYTES: usize = 24;
/// The most sections a file may have.
pub const MAX_SECTIONS: usize = 32;
/// The kernel version written into files.
pub const KERNEL_VERSION: &str = env!("CARGO_PKG_VERSION");

/// A section's tag: four ASCII bytes.
pub type Tag = [u8; 4];

/// The configuration, in canonical text ([`Config::to_text`]).
pub const CONFIG: Tag = *b"CONF";

/// What a file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// The whole agent: training resumes from it bit for bit.
    Checkpoint = 1,
    /// The networks needed to act and answer `safety` (a policy for deployment).
    Policy = 2,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Checkpoint => "checkpoint",
            Kind::Policy => "policy",
        }
    }
}

fn err(kind: K, message: impl Into<String>) -> Error {
    Error::Checkpoint { kind, message: message.into() }
}

/// One section to write: its tag and what writes it (called twice: to count, then to write).
pub struct SectionWriter<'a> {
    pub tag: Tag,
    pub write: &'a dyn Fn(&mut Writer<'_>),
}

/// The size of the file [`write`] would produce.
pub fn file_size(sections: &[SectionWriter<'_>]) -> usize {
    let mut n = HEADER_BYTES + ENTRY_BYTES * sections.len();
    for s in sections {
        let mut c = Writer::counter();
        (s.write)(&mut c);
        n += c.len();
    }
    n
}

/// Writes a file of `kind` into `out` (at least [`file_size`] bytes); returns the bytes used.
/// `config_hash` is the hash of the configuration whose text one of the sections holds.
pub fn write(
    kind: Kind,
    config_hash: u64,
    sections: &[SectionWriter<'_>],
    out: &mut [u8],
) -> Result<usize, Error> {
    if sections.len() > MAX_SECTIONS {
        return Err(err(K::Corrupt, format!("{} sections, more than {MAX_SECTIONS}", sections.len())));
    }
    let total = file_size(sections);
    if out.len() < total {
        return Err(Error::BufferTooSmall { needed: total, got: out.len() });
    }
    let out = &mut out[..total];
    let table_end = HEADER_BYTES + ENTRY_BYTES * sections.len();
    let mut off = table_end;
    for (i, s) in sections.iter().enumerate() {
        let (head, body) = out.split_at_mut(off);
        let mut c = Writer::counter();
        (s.write)(&mut c);
        let len = c.len();
        let mut w = Writer::new(&mut body[..len]);
        (s.write)(&mut w);
        if w.overflowed() || w.len() != len {
            return Err(err(K::Corrupt, "a section wrote another length than it counted"));
        }
        let crc = crc32(&body[..len]);
        let e = &mut head[HEADER_BYTES + ENTRY_BYTES * i..HEADER_BYTES + ENTRY_BYTES * (i + 1)];
        e[0..4].copy_from_slice(&s.tag);
        e[4..8].copy_from_slice(&crc.to_le_bytes());
        e[8..16].copy_from_slice(&(off as u64).to_le_bytes());
        e[16..24].copy_from_slice(&(len as u64).to_le_bytes());
        off += len;
    }
    let h = &mut out[..HEADER_BYTES];
    h[0..8].copy_from_slice(&MAGIC);
    h[8..10].copy_from_slice(&FORMAT_MAJOR.to_le_bytes());
    h[10..12].copy_from_slice(&FORMAT_MINOR.to_le_bytes());
    h[12..16].copy_from_slice(&(kind as u32).to_le_bytes());
    h[16..24].copy_from_slice(&config_hash.to_le_bytes());
    h[24..28].copy_from_slice(&(sections.len() as u32).to_le_bytes());
    h[28..32].fill(0);
    let v = KERNEL_VERSION.as_bytes();
    h[32..56].fill(0);
    h[32..32 + v.len().min(24)].copy_from_slice(&v[..v.len().min(24)]);
    h[60..64].fill(0);
    let crc = crc32_continue(crc32(&out[..56]), &out[HEADER_BYTES..table_end]);
    out[56..60].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Writes a file of `kind` into a new vector.
pub fn write_vec(kind: Kind, config_hash: u64, sections: &[SectionWriter<'_>]) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    out.try_reserve_exact(file_size(sections))
        .map_err(|_| Error::OutOfMemory { needed: file_size(sections), limit: None })?;
    out.resize(file_size(sections), 0);
    let n = write(kind, config_hash, sections, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// A file whose header, table and every section's CRC have been verified.
#[derive(Clone, Debug)]
pub struct File<'a> {
    pub kind: Kind,
    pub minor: u16,
    pub config_hash: u64,
    pub kernel_version: &'a str,
    sections: [(Tag, &'a [u8]); MAX_SECTIONS],
    n: usize,
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(x)
}

/// Verifies a file: magic, major version, header CRC, the section table, every section's CRC.
pub fn parse(bytes: &[u8]) -> Result<File<'_>, Error> {
    if bytes.len() < HEADER_BYTES {
        if bytes.len() >= 8 && bytes[..8] != MAGIC {
            return Err(err(K::Corrupt, "not an ites checkpoint (bad magic)"));
        }
        return Err(err(
            K::Corrupt,
            format!("truncated: {} bytes, shorter than the {HEADER_BYTES}-byte header", bytes.len()),
        ));
    }
    if bytes[..8] != MAGIC {
        return Err(err(K::Corrupt, "not an ites checkpoint (bad magic)"));
    }
    let major = u16_at(bytes, 8);
    if major != FORMAT_MAJOR {
        return Err(err(
            K::Version,
            format!(
                "format version {major}.{} is not readable by this kernel (reads {FORMAT_MAJOR}.x)",
                u16_at(bytes, 10)
            ),
        ));
    }
    let kind = match u32_at(bytes, 12) {
        1 => Kind::Checkpoint,
        2 => Kind::Policy,
        k => return Err(err(K::Corrupt, format!("unknown file kind {k}"))),
    };
    let n = u32_at(bytes, 24) as usize;
    if n > MAX_SECTIONS {
        return Err(err(K::Corrupt, format!("{n} sections, more than {MAX_SECTIONS}")));
    }
    let table_end = HEADER_BYTES + ENTRY_BYTES * n;
    if bytes.len() < table_end {
        return Err(err(
            K::Corrupt,
            format!("truncated: {} bytes, the section table ends at {table_end}", bytes.len()),
        ));
    }
    let crc = crc32_continue(crc32(&bytes[..56]), &bytes[HEADER_BYTES..table_end]);
    if crc != u32_at(bytes, 56) || u32_at(bytes, 60) != 0 {
        return Err(err(K::Corrupt, "the header's CRC does not match (corrupt header or section table)"));
    }
    let version = &bytes[32..56];
    let vlen = version.iter().position(|&b| b == 0).unwrap_or(24);
    let kernel_version = core::str::from_utf8(&version[..vlen]).unwrap_or("?");
    let mut sections = [(*b"\0\0\0\0", &bytes[..0]); MAX_SECTIONS];
    for (i, slot) in sections.iter_mut().enumerate().take(n) {
        let e = HEADER_BYTES + ENTRY_BYTES * i;
        let mut tag = [0u8; 4];
        tag.copy_from_slice(&bytes[e..e + 4]);
        let (crc, off, len) = (u32_at(bytes, e + 4), u64_at(bytes, e + 8), u64_at(bytes, e + 16));
        let name = tag_name(&tag);
        let end = off.checked_add(len).filter(|&end| end <= bytes.len() as u64);
        let Some(end) = end else {
            return Err(err(
                K::Corrupt,
                format!(
                    "truncated: section {name} ends at byte {}, the file has {}",
                    off.saturating_add(len),
                    bytes.len()
                ),
            ));
        };
        if (off as usize) < table_end {
            return Err(err(K::Corrupt, format!("section {name} overlaps the header")));
        }
        let data = &bytes[off as usize..end as usize];
        if crc32(data) != crc {
            return Err(err(K::Corrupt, format!("section {name}: CRC mismatch (the data is corrupt)")));
        }
        *slot = (tag, data);
    }
    Ok(File { kind, minor: u16_at(bytes, 10), config_hash: u64_at(bytes, 16), kernel_version, sections, n })
}

/// A tag as text (for messages).
pub fn tag_name(tag: &Tag) -> String {
    tag.iter().map(|&b| if b.is_ascii_graphic() { b as char } else { '?' }).collect()
}

impl<'a> File<'a> {
    /// The section tagged `tag`, if present.
    pub fn section(&self, tag: Tag) -> Option<&'a [u8]> {
        self.sections[..self.n].iter().find(|(t, _)| *t == tag).map(|(_, d)| *d)
    }

    /// The tags present, in file order.
    pub fn tags(&self) -> impl Iterator<Item = Tag> + '_ {
        self.sections[..self.n].iter().map(|(t, _)| *t)
    }

    /// The configuration the file was written with (its hash checked against the header).
    pub fn config(&self) -> Result<Config, Error> {
        let text = self.section(CONFIG).ok_or_else(|| err(K::Corrupt, "no CONF section"))?;
        let text =
            core::str::from_utf8(text).map_err(|_| err(K::Corrupt, "the CONF section is not UTF-8"))?;
        let cfg = Config::from_text(text).map_err(|e| err(K::Corrupt, format!("the CONF section: {e}")))?;
        if cfg.text_hash() != self.config_hash {
            return Err(err(K::Corrupt, "the configuration does not match the header's hash"));
        }
        Ok(cfg)
    }

    /// Refuses a file of another kind.
    pub fn expect(&self, kind: Kind) -> Result<(), Error> {
        if self.kind == kind {
            return Ok(());
        }
        Err(err(K::WrongKind, format!("the file is a {}, not a {}", self.kind.name(), kind.name())))
    }
}

/// Writes `bytes` to `path` so that a crash at any moment leaves either the old file or the
/// new one: a temporary file in the same folder, flushed to disk, renamed over `path`, then
/// the folder synced (on Unix).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().ok_or_else(|| std::io::Error::other("the path has no file name"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = dir.join(tmp_name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        #[cfg(unix)]
        std::fs::File::open(dir)?.sync_all()?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Reads a whole file, with the error naming the path.
pub fn read(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| err(K::Io, format!("{}: {e}", path.display())))
}

/// Writes with [`write_atomic`], with the error naming the path.
pub fn save(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    write_atomic(path, bytes).map_err(|e| err(K::Io, format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let text = b"hello".to_vec();
        let a = |w: &mut Writer<'_>| w.bytes(&text);
        let b = |w: &mut Writer<'_>| w.f32s(&[1.0, 2.0]);
        write_vec(
            Kind::Checkpoint,
            7,
            &[SectionWriter { tag: *b"AAAA", write: &a }, SectionWriter { tag: *b"BBBB", write: &b }],
        )
        .unwrap()
    }

    #[test]
    fn sections_come_back() {
        let bytes = sample();
        let f = parse(&bytes).unwrap();
        assert_eq!(f.kind, Kind::Checkpoint);
        assert_eq!(f.config_hash, 7);
        assert_eq!(f.section(*b"AAAA"), Some(&b"hello"[..]));
        assert_eq!(f.section(*b"BBBB").map(|s| s.len()), Some(8 + 8));
        assert_eq!(f.kernel_version, KERNEL_VERSION);
        assert!(f.section(*b"CCCC").is_none());
    }

    #[test]
    fn every_truncation_and_every_flipped_byte_is_refused() {
        let bytes = sample();
        for cut in 0..bytes.len() {
            assert!(parse(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x10;
            assert!(parse(&b).is_err(), "flipped byte {i}");
        }
        let mut b = bytes.clone();
        b[8] = 2;
        match parse(&b) {
            Err(Error::Checkpoint { kind: K::Version, .. }) => {}
            other => panic!("expected a version error, got {other:?}"),
        }
    }

    #[test]
    fn atomic_writes_replace_the_file() {
        let dir = std::env::temp_dir().join(format!("ites-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.ckpt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file is left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
