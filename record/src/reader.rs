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
                    r += RECORD_HEAD + len as usize;
                }
            }
        }
        off = end;
    }
    None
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
