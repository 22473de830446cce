//! The crate's one error type.

/// Everything that can go wrong in `adp-core`: bad shapes, bad values, bad configuration.
///
/// A NaN or infinite *action* or *position* is not an error: the gate turns it into a
/// full-vision decision (SPEC §4). Errors are for programming mistakes and bad
/// configuration, and each message says which argument was wrong and what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An array had the wrong length or shape.
    #[error("{name}: expected {expected}, got {got}")]
    Shape {
        /// The argument's name.
        name: &'static str,
        /// The expected shape, in words.
        expected: String,
        /// What was passed.
        got: String,
    },
    /// A value was out of its domain (NaN score, ratio outside (0, 1], ...).
    #[error("{name}: {message}")]
    Value {
        /// The argument's name.
        name: &'static str,
        /// What was wrong.
        message: String,
    },
    /// A configuration could not be read or names an unknown key or value.
    #[error("config: {0}")]
    Config(String),
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The longest excerpt of a user's value that an error message quotes.
pub const BRIEF_CHARS: usize = 80;

/// `text` cut to at most [`BRIEF_CHARS`] characters (with `…` and the full length when
/// cut), so that an error message never echoes a whole value (a million-element list, a
/// 10⁶-digit integer).
///
/// ```
/// let long = "7".repeat(1000);
/// let cut = adp_core::error::brief(&long);
/// assert!(cut.chars().count() < 120 && cut.ends_with("(1000 characters)"));
/// assert_eq!(adp_core::error::brief("0.5"), "0.5");
/// ```
pub fn brief(text: &str) -> String {
    let mut chars = text.char_indices();
    match chars.nth(BRIEF_CHARS) {
        None => text.to_string(),
        Some((end, _)) => format!("{}… ({} characters)", &text[..end], text.chars().count()),
    }
}
