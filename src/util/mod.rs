//! Small shared pieces: seeded randomness, outputs that are checked first and appear whole or
//! not at all (`output`, `atomic`), CSV helpers.

pub mod atomic;
pub mod csv;
pub mod merge;
pub mod output;
pub mod owner;
pub mod process;
pub mod progress;
pub mod rng;
pub mod shard;

pub use atomic::AtomicFile;
pub use rng::Rng;

/// `n` and the noun in its number: `1 scene`, `2 scenes` (`many` for irregular plurals).
pub fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// `e` and its sources as one line, `outer: inner: ...`; a source whose text its parent already
/// shows is not repeated. Libraries often keep the useful part (`No space left on device`) in a
/// source and print only `I/O error from writing...` themselves.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut line = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        source = s.source();
    }
    one_line(&line)
}

/// `text` as one line of plain words. Some libraries' errors span lines with terminal colours
/// and a backtrace box (binrw's, inside mcap's record errors): the colour codes, the box and the
/// source locations go, and the lines that say something are joined.
pub fn one_line(text: &str) -> String {
    if !text.contains(['\n', '\r', '\u{1b}']) {
        return text.to_owned();
    }
    let mut plain = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // A CSI sequence: ESC [ parameters, up to a final letter.
            if chars.next() == Some('[') {
                for f in chars.by_ref() {
                    if f.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
        } else {
            plain.push(c);
        }
    }
    let mut out = String::new();
    for line in plain.lines() {
        let mut l = line.trim();
        let boxed = l.chars().any(|c| ('\u{2500}'..='\u{257f}').contains(&c));
        if l.is_empty() || boxed || l.starts_with("at ") {
            continue;
        }
        // A backtrace frame's number and the "Error:" it repeats.
        if let Some((n, rest)) = l.split_once(": ")
            && n.chars().all(|c| c.is_ascii_digit())
        {
            l = rest;
        }
        l = l.strip_prefix("Error: ").unwrap_or(l);
        if !(out.is_empty() || out.ends_with(':') || out.ends_with('(') || l.starts_with(')')) {
            out.push(';');
        }
        if !(out.is_empty() || out.ends_with('(') || l.starts_with(')')) {
            out.push(' ');
        }
        out.push_str(l);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_boxed_coloured_error_becomes_one_line_of_its_words() {
        // binrw's error inside mcap's, as a corrupt MCAP summary gives it.
        let text = "not a readable MCAP scene set (Record parse failed: \n \u{2578}\u{2501}\u{2501} Backtrace \u{2501}\u{2578}\n\n 0: \u{1b}[1m\u{1b}[1mError: invalid utf-8 sequence of 1 bytes from index 5 at 0x6\u{1b}[22m\n           \u{1b}[1mWhile parsing field 'name' in SchemaHeader\u{1b}[22m\u{1b}[22m\n     at /root/.cargo/registry/src/mcap-0.26.0/src/records.rs:218\n\n \u{2578}\u{2501}\u{2578}\n\n)";
        assert_eq!(
            super::one_line(text),
            "not a readable MCAP scene set (Record parse failed: invalid utf-8 sequence of 1 bytes from index 5 at 0x6; While parsing field 'name' in SchemaHeader)"
        );
        assert_eq!(super::one_line("plain: words"), "plain: words");
    }
}

/// The bytes of `path`, a regular file of at most `limit` bytes (a device, FIFO or socket such
/// as /dev/zero or /dev/urandom would be read until the memory runs out): every input a command
/// reads whole goes through this.
pub fn read_bounded(path: &std::path::Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let bad = |msg: String| std::io::Error::new(std::io::ErrorKind::InvalidInput, msg);
    let f = std::fs::File::open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(bad("not a regular file (a device, FIFO or socket); give a file".into()));
    }
    if meta.len() > limit {
        return Err(bad(format!("{} bytes, more than the {limit} an input of this kind may have", meta.len())));
    }
    let mut out = Vec::with_capacity(meta.len() as usize);
    f.take(limit + 1).read_to_end(&mut out)?;
    if out.len() as u64 > limit {
        return Err(bad(format!("grew past the {limit} bytes an input of this kind may have while read")));
    }
    Ok(out)
}
