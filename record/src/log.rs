//! The log channel `/ites/log` (`foxglove.Log` in JSON): evaluations and warnings, shown by
//! Foxglove's and Lichtblick's Log panel. Written with `write!` into the recorder's buffer;
//! a message's length is bounded by [`LOG_MAX`].

use std::io::Write;

pub const LOG_SCHEMA_NAME: &str = "foxglove.Log";
/// The JSON Schema embedded for `/ites/log` (`foxglove.Log`).
pub const LOG_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"level":{"type":"integer","minimum":0,"maximum":5,"description":"0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}},"required":["timestamp","level","message","name","file","line"]}"#;

/// A log message's level (`foxglove.LogLevel`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
}

/// Longest log text kept (longer ones are cut at a character boundary, marked `…`), and
/// longest name.
pub const LOG_TEXT_MAX: usize = 1024;
const LOG_NAME_MAX: usize = 64;
/// Upper bound of a log message: its frame, and text and name escaped (at most 6 bytes a
/// byte: `\u001f`).
pub const LOG_MAX: usize = 160 + 6 * (LOG_TEXT_MAX + LOG_NAME_MAX);

pub(crate) fn time(out: &mut Vec<u8>, ns: u64) {
    let _ = write!(out, r#"{{"sec":{},"nsec":{}}}"#, ns / 1_000_000_000, ns % 1_000_000_000);
}

/// A JSON string's contents (quotes, backslashes and control characters escaped).
fn escaped(out: &mut Vec<u8>, s: &str) {
    for c in s.chars() {
        match c {
            '"' => out.extend_from_slice(b"\\\""),
            '\\' => out.extend_from_slice(b"\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => {
                let mut b = [0u8; 4];
                out.extend_from_slice(c.encode_utf8(&mut b).as_bytes());
            }
        }
    }
}

/// The longest prefix of `s` of at most `max` bytes that ends at a character boundary.
pub fn cut(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut n = max;
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    &s[..n]
}

/// One `foxglove.Log` (text cut to [`LOG_TEXT_MAX`] bytes).
pub fn log(out: &mut Vec<u8>, ns: u64, level: Level, name: &str, text: &str) {
    out.extend_from_slice(br#"{"timestamp":"#);
    time(out, ns);
    let _ = write!(out, r#","level":{},"message":""#, level as u8);
    let t = cut(text, LOG_TEXT_MAX);
    escaped(out, t);
    if t.len() < text.len() {
        out.extend_from_slice("…".as_bytes());
    }
    out.extend_from_slice(br#"","name":""#);
    escaped(out, cut(name, LOG_NAME_MAX));
    out.extend_from_slice(br#"","file":"","line":0}"#);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_escape_cut_and_fit_their_bound() {
        let mut b = Vec::new();
        let long = "é\"\n".repeat(600);
        log(&mut b, 5, Level::Warning, "eval", &long);
        assert!(b.len() <= LOG_MAX, "{}", b.len());
        let mut c = Vec::new();
        log(&mut c, 5, Level::Info, &"\u{1}".repeat(100), &"\u{1}".repeat(2000));
        assert!(c.len() <= LOG_MAX, "{}", c.len());
        let s = String::from_utf8(b).unwrap();
        assert!(s.contains(r#""level":3"#) && s.contains(r#"\"\u000a"#) && s.contains('…'), "{s}");
    }
}
