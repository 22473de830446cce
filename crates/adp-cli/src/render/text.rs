//! Terminal safety: names and values from a log (topics, schema names, metadata such as
//! `task` or `preset`, file names, decoders' messages) are shown with their control
//! characters escaped in every output people read (the table, the summaries, `inspect`,
//! stderr), so that a log cannot clear the screen, retitle the terminal or overwrite a
//! row. JSON Lines and CSV carry them exactly.
//!
//! - [`escape`]: a name or value inside a line: every control character, newline
//!   included, and the bidirectional overrides become visible escapes (`\x1b`, `\n`,
//!   `\u{202e}`);
//! - [`escape_lines`]: a whole text: the same, but its own line breaks are kept.
//!
//! ```
//! use adp_cli::render::text::{escape, escape_lines};
//! assert_eq!(escape("/cam\x1b[2J\r\nok"), "/cam\\x1b[2J\\r\\nok");
//! assert_eq!(escape_lines("a\x07\nb\n"), "a\\x07\nb\n");
//! assert_eq!(escape("/arm/ee_pose"), "/arm/ee_pose");
//! ```

use std::borrow::Cow;
use std::fmt::Write as _;

/// Whether `c` is shown escaped: C0 and C1 controls, DEL, the bidirectional
/// embedding, override and isolate characters and marks (which reorder what follows
/// them: U+200E, U+200F, U+061C), and the line and paragraph separators (U+2028,
/// U+2029, which split a line for some readers).
fn unsafe_char(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{202a}'..='\u{202e}'
                | '\u{2066}'..='\u{2069}'
                | '\u{200e}'
                | '\u{200f}'
                | '\u{061c}'
                | '\u{2028}'
                | '\u{2029}'
        )
}

fn escaped(s: &str, keep_newlines: bool) -> Cow<'_, str> {
    let keep = |c: char| !unsafe_char(c) || (keep_newlines && c == '\n');
    if s.chars().all(keep) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            c if keep(c) => out.push(c),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if u32::from(c) < 0x100 => {
                let _ = write!(out, "\\x{:02x}", u32::from(c));
            }
            c => {
                let _ = write!(out, "\\u{{{:x}}}", u32::from(c));
            }
        }
    }
    Cow::Owned(out)
}

/// A name or value, its control characters (newlines included) escaped.
pub fn escape(s: &str) -> Cow<'_, str> {
    escaped(s, false)
}

/// A whole text, its control characters escaped except its line breaks.
pub fn escape_lines(s: &str) -> Cow<'_, str> {
    escaped(s, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_control_character_is_escaped_and_nothing_else() {
        for c in (0u32..0x110000).filter_map(char::from_u32) {
            let s = c.to_string();
            let e = escape(&s);
            if unsafe_char(c) {
                assert!(
                    e.starts_with('\\') && e.chars().all(|c| !unsafe_char(c)),
                    "{c:?}"
                );
            } else {
                assert_eq!(e, s, "{c:?}");
            }
        }
        assert_eq!(escape("\u{9b}31m"), "\\x9b31m");
        assert_eq!(escape("a\u{202e}b"), "a\\u{202e}b");
        for mark in ['\u{200e}', '\u{200f}', '\u{061c}', '\u{2028}', '\u{2029}'] {
            assert!(unsafe_char(mark), "{mark:?}");
        }
        assert_eq!(
            escape_lines("\x1b]0;title\x07\r\n"),
            "\\x1b]0;title\\x07\\r\n"
        );
        assert_eq!(escape("tâche ✓"), "tâche ✓", "printable text is untouched");
    }
}
