//! The progress bar on a terminal's stderr, told of the bytes a replay reads.

use std::io::IsTerminal;
use std::path::Path;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Bytes above which one file gets a progress bar on a terminal.
pub const BAR_BYTES: u64 = 64 << 20;

/// A progress bar over a number of bytes; none when stderr is not a terminal.
#[derive(Debug, Clone, Default)]
pub struct Bar(Option<ProgressBar>);

struct Bytes(ProgressBar);

impl adp_replay::Progress for Bytes {
    fn read(&self, bytes: u64) {
        self.0.inc(bytes);
    }
    fn again(&self, bytes: u64) {
        self.0.inc_length(bytes);
    }
}

impl Bar {
    /// A bar over `total` bytes.
    pub fn over(total: u64) -> Self {
        if !std::io::stderr().is_terminal() {
            return Bar(None);
        }
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template(
            "{spinner} {bar:40} {bytes}/{total_bytes} {bytes_per_sec} eta {eta} {msg}",
        ) {
            bar.set_style(style);
        }
        Bar(Some(bar))
    }

    /// A bar over one file, when it is large enough to need one ([`BAR_BYTES`]).
    pub fn over_file(path: &Path) -> Self {
        let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        if size >= BAR_BYTES {
            Bar::over(size)
        } else {
            Bar(None)
        }
    }

    /// The bar as the replay's [`Progress`](adp_replay::Progress).
    pub fn progress(&self) -> Option<Box<dyn adp_replay::Progress>> {
        self.0
            .clone()
            .map(|b| Box::new(Bytes(b)) as Box<dyn adp_replay::Progress>)
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}
