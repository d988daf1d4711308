//! Small shared pieces: seeded randomness, outputs that are checked first and appear whole or
//! not at all (`output`, `atomic`), CSV helpers.

pub mod atomic;
pub mod csv;
pub mod output;
pub mod process;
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
    line
}
