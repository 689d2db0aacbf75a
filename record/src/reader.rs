//! Reading a recording: the metadata, the channels and the `ites.step.v1` messages, up to
//! where the file ends or stops being readable.

use std::collections::BTreeMap;
use std::path::Path;

use ites::ites::Config;
use ites::ites::checkpoint::KERNEL_VERSION;
use mcap::read::{ChunkFlattener, Options};
use mcap::records::Record;

use crate::layout::{self, Dims, Message};
use crate::{FORMAT_VERSION, METADATA_NAME, PROFILE, RecordError, START_ATTACHMENT, STEP_CHANNEL};

/// A channel of the file and its message count.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    pub id: u16,
    pub topic: String,
    pub encoding: String,
    pub messages: u64,
}

/// A recording as read.
#[derive(Clone, Debug)]
pub struct Recording {
    /// The `ites` metadata record (all its keys).
    pub metadata: BTreeMap<String, String>,
    /// The recorded configuration (parsed from the metadata, its hash checked).
    pub config: Config,
    pub seed: u64,
    pub env: String,
    pub env_version: String,
    pub dims: Dims,
    pub channels: Vec<Channel>,
    /// The `ites.step.v1` messages read, in file order, with their log times.
    pub messages: Vec<(u64, Message)>,
    /// The file's data section ended properly (a finished recording).
    pub complete: bool,
    /// Why reading stopped early (a truncated or damaged file), when it did.
    pub stopped: Option<String>,
    /// The file's size in bytes.
    pub size: u64,
    /// The checkpoint the recording starts from (a resumed run's; `None`: a fresh agent).
    pub start: Option<Vec<u8>>,
}

impl Recording {
    /// Messages up to and including the last episode end (what replay uses).
    pub fn complete_prefix(&self) -> usize {
        self.messages.iter().rposition(|(_, m)| matches!(m, Message::End(_))).map_or(0, |i| i + 1)
    }
}

/// Reads the recording at `path`.
pub fn read_file(path: &Path) -> Result<Recording, RecordError> {
    read(&std::fs::read(path)?)
}

/// MCAP's opcode of a chunk record.
const OP_CHUNK: u8 = 0x06;
/// An MCAP record's opcode and length prefix.
const RECORD_HEAD: usize = 9;

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at.checked_add(4)?)?.try_into().ok()?))
}

/// The offset of the first damaged top-level record, and why: a record that runs past the end
/// of the file (a truncated file, or a length field that is garbage), or a chunk whose fields
/// or uncompressed records do not fit inside it. Walks the top-level records from the magic
/// on; `None` when every record up to the end (or up to a final fragment shorter than a record
/// head, which the mcap reader reports as an early end) is whole.
fn first_damage(bytes: &[u8]) -> Option<(usize, String)> {
    let mut off = mcap::MAGIC.len();
    while let Some(len) = le_u64(bytes, off + 1) {
        let body = off + RECORD_HEAD;
        let Some(end) =
            usize::try_from(len).ok().and_then(|l| body.checked_add(l)).filter(|&e| e <= bytes.len())
        else {
            return Some((
                off,
                format!(
                    "the record at byte {off} claims {len} bytes, past the end of the file ({} bytes)",
                    bytes.len()
                ),
            ));
        };
        if let Some(why) = field_damage(bytes[off], &bytes[body..end]) {
            return Some((off, format!("the record at byte {off} (opcode {:#04x}): {why}", bytes[off])));
        }
        if bytes[off] == OP_CHUNK {
            // message_start_time, message_end_time, uncompressed_size (u64 each),
            // uncompressed_crc (u32), compression (u32-prefixed string), records (u64-prefixed).
            let bad = |why: String| Some((off, format!("the chunk at byte {off}: {why}")));
            let Some(clen) = le_u32(bytes, body + 28).map(|c| c as usize).filter(|&c| body + 40 + c <= end)
            else {
                return bad("its fields run past its end".into());
            };
            let rlen_at = body + 32 + clen;
            let rlen = le_u64(bytes, rlen_at).unwrap_or(u64::MAX);
            let recs = rlen_at + 8;
            let Some(recs_end) =
                usize::try_from(rlen).ok().and_then(|l| recs.checked_add(l)).filter(|&e| e <= end)
            else {
                return bad(format!("its records ({rlen} bytes) run past its end"));
            };
            if clen == 0 {
                let mut r = recs;
                while r < recs_end {
                    let left = recs_end - r;
                    let len = (left >= RECORD_HEAD)
                        .then(|| le_u64(bytes, r + 1))
                        .flatten()
                        .filter(|&l| l <= (left - RECORD_HEAD) as u64);
                    let Some(len) = len else {
                        return bad(format!(
                            "its record at byte {r} runs past the chunk's end (byte {recs_end})"
                        ));
                    };
                    let inner = &bytes[r + RECORD_HEAD..r + RECORD_HEAD + len as usize];
                    if let Some(why) = field_damage(bytes[r], inner) {
                        return bad(format!("its record at byte {r} (opcode {:#04x}): {why}", bytes[r]));
                    }
                    r += RECORD_HEAD + len as usize;
                }
            }
        }
        off = end;
    }
    None
}

/// One field of an MCAP record, as far as its length goes.
#[derive(Clone, Copy)]
enum F {
    /// So many fixed bytes.
    Fixed(usize),
    /// A u32-prefixed string or byte array.
    Str,
    /// A u64-prefixed byte array.
    Bytes8,
    /// A u32-prefixed (in bytes) map of string keys and values.
    StrMap,
    /// A u32-prefixed (in bytes) map or array of fixed-size entries.
    Table,
    /// The rest of the record.
    Rest,
}

/// The fields of the record types the mcap reader decodes (MCAP specification, v0).
fn fields(op: u8) -> &'static [F] {
    use F::*;
    match op {
        0x01 => &[Str, Str],                                        // Header
        0x03 => &[Fixed(2), Str, Str, Str],                         // Schema
        0x04 => &[Fixed(4), Str, Str, StrMap],                      // Channel
        0x07 => &[Fixed(2), Table],                                 // MessageIndex
        0x08 => &[Fixed(32), Table, Fixed(8), Str, Fixed(16)],      // ChunkIndex
        0x09 => &[Fixed(16), Str, Str, Bytes8, Fixed(4)],           // Attachment
        0x0A => &[Fixed(40), Str, Str],                             // AttachmentIndex
        0x0B => &[Fixed(8), Fixed(2), Fixed(16), Fixed(16), Table], // Statistics
        0x0C => &[Str, StrMap],                                     // Metadata
        0x0D => &[Fixed(16), Str],                                  // MetadataIndex
        _ => &[Rest],
    }
}

/// Why a record's length-prefixed fields do not fit in its body, if they do not. The mcap
/// reader (0.26, through binrw) reserves a string's or an array's claimed length before it
/// reads it, so a claimed length must be checked against the record's own before mcap sees
/// it: a Channel claiming a 2.7·10⁹-byte topic in a 60-byte record is damage, not a request
/// for 2.7 GB (fuzz/regressions/recording/mcap-channel-string-length-reserved-unchecked).
fn field_damage(op: u8, body: &[u8]) -> Option<String> {
    let mut at = 0usize;
    let take = |at: &mut usize, n: u64, what: &str| -> Result<(), String> {
        let left = (body.len() - *at) as u64;
        if n > left {
            return Err(format!("a {what} of {n} bytes at byte {} of {} in the record", *at, body.len()));
        }
        *at += n as usize;
        Ok(())
    };
    let prefix4 = |at: &mut usize| -> Result<u64, String> {
        let v = le_u32(body, *at).ok_or_else(|| format!("a length prefix cut off at byte {}", *at))?;
        *at += 4;
        Ok(v as u64)
    };
    let mut walk = || -> Result<(), String> {
        for f in fields(op) {
            match *f {
                F::Fixed(n) => take(&mut at, n as u64, "fixed field")?,
                F::Str => {
                    let n = prefix4(&mut at)?;
                    take(&mut at, n, "string")?;
                }
                F::Bytes8 => {
                    let n =
                        le_u64(body, at).ok_or_else(|| format!("a length prefix cut off at byte {at}"))?;
                    at += 8;
                    take(&mut at, n, "byte array")?;
                }
                F::Table => {
                    let n = prefix4(&mut at)?;
                    take(&mut at, n, "table")?;
                }
                F::StrMap => {
                    let n = prefix4(&mut at)?;
                    let start = at;
                    take(&mut at, n, "map")?;
                    let end = at;
                    let mut e = start;
                    while e < end {
                        for what in ["map key", "map value"] {
                            let k = le_u32(body, e)
                                .filter(|_| e + 4 <= end)
                                .ok_or_else(|| format!("a {what}'s length prefix cut off at byte {e}"))?
                                as usize;
                            e += 4;
                            if k > end - e {
                                return Err(format!("a {what} of {k} bytes at byte {e}, past its map's end"));
                            }
                            e += k;
                        }
                    }
                }
                F::Rest => at = body.len(),
            }
        }
        Ok(())
    };
    walk().err()
}

fn meta<'a>(m: &'a BTreeMap<String, String>, key: &str) -> Result<&'a str, RecordError> {
    m.get(key).map(String::as_str).ok_or_else(|| RecordError::Corrupt(format!("the metadata has no {key}")))
}

/// Reads a recording from its bytes. A file that ends early or is damaged part-way reads up
/// to the damage ([`Recording::stopped`] says why); a file that is not MCAP, not an ites
/// recording, or of another format or kernel version is an error.
pub fn read(bytes: &[u8]) -> Result<Recording, RecordError> {
    if bytes.is_empty() {
        return Err(RecordError::Empty);
    }
    if bytes.len() < mcap::MAGIC.len() || bytes[..mcap::MAGIC.len()] != *mcap::MAGIC {
        return Err(RecordError::Mcap("no MCAP magic at the start".into()));
    }
    // The mcap reader (0.26, `ChunkFlattener`) trusts record lengths: a length near 2⁶⁴
    // overflows `9 + len` (a panic where overflow is checked, a slice out of range where it
    // is not), and a record that overruns its uncompressed chunk underflows the chunk's
    // remaining count. So the framing is checked first, and a file reads up to its first
    // damaged record, as any damaged file does.
    let damage = first_damage(bytes);
    if let Some((at, why)) = &damage
        && *at == mcap::MAGIC.len()
    {
        // Not even the header record is whole.
        return Err(RecordError::Mcap(why.clone()));
    }
    let readable = damage.as_ref().map_or(bytes, |(at, _)| &bytes[..*at]);
    let mut records = ChunkFlattener::new_with_options(readable, Options::IgnoreEndMagic.into())?;
    let mut metadata: Option<BTreeMap<String, String>> = None;
    let mut channels: Vec<Channel> = Vec::new();
    let mut raw: Vec<(u64, u16, Vec<u8>)> = Vec::new();
    let mut complete = false;
    let mut stopped = None;
    let mut first = true;
    let mut start: Option<Vec<u8>> = None;
    loop {
        let rec = match records.next() {
            None => break,
            Some(Ok(r)) => r,
            Some(Err(e)) => {
                // Where the file was cut before damage, the reader's error is (or comes
                // before) the cut: say both.
                let why = match &damage {
                    Some((_, what)) => format!("{}; {what}", crate::describe(&e)),
                    None => crate::describe(&e),
                };
                if first {
                    return Err(RecordError::Mcap(why));
                }
                stopped = Some(why);
                break;
            }
        };
        if first {
            match &rec {
                Record::Header(h) if h.profile == PROFILE => {}
                Record::Header(h) => {
                    return Err(RecordError::NotARecording(format!(
                        "MCAP profile {:?}, not {PROFILE:?}",
                        h.profile
                    )));
                }
                _ => return Err(RecordError::Mcap("the first record is not a header".into())),
            }
            first = false;
            continue;
        }
        match rec {
            Record::Metadata(m) if m.name == METADATA_NAME && metadata.is_none() => {
                metadata = Some(m.metadata);
            }
            Record::Channel(c) if !channels.iter().any(|k| k.id == c.id) => {
                channels.push(Channel {
                    id: c.id,
                    topic: c.topic,
                    encoding: c.message_encoding,
                    messages: 0,
                });
            }
            Record::Message { header, data } => {
                raw.push((header.log_time, header.channel_id, data.into_owned()));
            }
            Record::Attachment { header, data, .. } if header.name == START_ATTACHMENT && start.is_none() => {
                start = Some(data.into_owned());
            }
            Record::DataEnd(_) => {
                complete = true;
                break;
            }
            _ => {}
        }
    }
    if !complete && stopped.is_none() {
        stopped = damage.map(|(_, why)| why);
    }
    let Some(metadata) = metadata else {
        return Err(match stopped {
            Some(e) => RecordError::Corrupt(format!("the file ends before its metadata ({e})")),
            None => RecordError::NotARecording("no ites metadata record".into()),
        });
    };
    let format = meta(&metadata, "format_version")?;
    if format != FORMAT_VERSION.to_string() {
        return Err(RecordError::Version(format!(
            "format version {format}; this build reads version {FORMAT_VERSION}"
        )));
    }
    let kernel = meta(&metadata, "kernel_version")?;
    if kernel != KERNEL_VERSION {
        return Err(RecordError::Version(format!(
            "recorded by kernel {kernel}; this is kernel {KERNEL_VERSION} (replay needs the same kernel)"
        )));
    }
    let config = Config::from_text(meta(&metadata, "config")?)
        .map_err(|e| RecordError::Corrupt(format!("the recorded configuration: {e}")))?;
    let hash = format!("{:016x}", config.text_hash());
    let recorded = meta(&metadata, "config_hash")?;
    if hash != recorded {
        return Err(RecordError::Corrupt(format!(
            "the configuration's hash is {hash}, the metadata says {recorded}"
        )));
    }
    let seed = meta(&metadata, "seed")?
        .parse::<u64>()
        .map_err(|_| RecordError::Corrupt("the metadata's seed is not a number".into()))?;
    let start = match (meta(&metadata, "start").unwrap_or("fresh"), start) {
        ("fresh", None) => None,
        (START_ATTACHMENT, Some(b)) => {
            // The start checkpoint must be of the recorded configuration.
            // Its header and configuration only: replay builds the agent (and reports a
            // damaged section); reading allocates no agent.
            let (kind, cfg) = ites::ites::Agent::file_config(&b)
                .map_err(|e| RecordError::Corrupt(format!("the start checkpoint: {e}")))?;
            if kind != ites::ites::checkpoint::Kind::Checkpoint {
                return Err(RecordError::Corrupt("the start attachment is not a checkpoint".into()));
            }
            if cfg.text_hash() != config.text_hash() {
                return Err(RecordError::Corrupt(
                    "the start checkpoint's configuration is not the recorded one".into(),
                ));
            }
            Some(b)
        }
        (START_ATTACHMENT, None) => {
            return Err(RecordError::Corrupt(
                "the metadata names a start checkpoint the file does not hold".into(),
            ));
        }
        (s, _) => return Err(RecordError::Corrupt(format!("the metadata's start is {s:?}"))),
    };
    let dims = Dims::of(&config.task);
    let step_id =
        channels.iter().find(|c| c.topic == STEP_CHANNEL && c.encoding == STEP_CHANNEL).map(|c| c.id);
    let Some(step_id) = step_id else {
        if stopped.is_some() {
            return Err(RecordError::Corrupt("the file ends before its step channel".into()));
        }
        return Err(RecordError::NotARecording(format!("no {STEP_CHANNEL} channel")));
    };
    let mut messages = Vec::new();
    for (t, ch, data) in raw {
        if let Some(c) = channels.iter_mut().find(|c| c.id == ch) {
            c.messages += 1;
        }
        if ch == step_id {
            match layout::decode(&dims, &data) {
                Ok(m) => messages.push((t, m)),
                Err(e) => {
                    // The damage comes before anything the MCAP reader stopped at.
                    stopped = Some(format!("message {}: {e}", messages.len()));
                    break;
                }
            }
        }
    }
    Ok(Recording {
        env: meta(&metadata, "env")?.into(),
        env_version: meta(&metadata, "env_version")?.into(),
        metadata,
        config,
        seed,
        dims,
        channels,
        messages,
        complete: complete && stopped.is_none(),
        stopped,
        size: bytes.len() as u64,
        start,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(topic_len: u32, topic: &[u8]) -> Vec<u8> {
        let mut b = vec![1, 0, 1, 0];
        b.extend_from_slice(&topic_len.to_le_bytes());
        b.extend_from_slice(topic);
        b.extend_from_slice(&4u32.to_le_bytes());
        b.extend_from_slice(b"ites");
        b.extend_from_slice(&0u32.to_le_bytes());
        b
    }

    #[test]
    fn length_prefixes_inside_a_record_are_checked_against_the_record() {
        assert_eq!(field_damage(0x04, &channel(5, b"/step")), None);
        // The fuzzer's find: a topic claiming 2.7·10⁹ bytes in a 25-byte record.
        let why = field_damage(0x04, &channel(2_675_965_952, b"/step")).unwrap();
        assert!(why.contains("string of 2675965952 bytes"), "{why}");
        // A map entry past its map's end.
        let mut c = channel(5, b"/step");
        let n = c.len();
        c[n - 4..].copy_from_slice(&8u32.to_le_bytes());
        c.extend_from_slice(&[1, 0, 0, 0, b'k', 9, 0, 0]);
        let why = field_damage(0x04, &c).unwrap();
        assert!(why.contains("map value"), "{why}");
        // Cut off before a prefix; an opcode whose body is opaque is never damage here.
        assert!(field_damage(0x01, &[3, 0]).unwrap().contains("cut off"));
        assert_eq!(field_damage(0x05, &[]), None);
    }
}
