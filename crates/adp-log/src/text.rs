//! Names from a log as messages show them.

/// A name as a message shows it: at most 80 characters, then its length
/// (`"/a…a… (1048584 bytes)"`), so that a crafted name of any size costs a message
/// its first 80 characters.
pub(crate) fn short(name: &str) -> String {
    match name.char_indices().nth(80) {
        Some((at, _)) => format!("{}… ({} bytes)", &name[..at], name.len()),
        None => name.to_string(),
    }
}
