//! SIGINT, SIGTERM, SIGHUP and SIGXFSZ: the outputs' temporary files are removed, then the
//! process ends as the signal would have ended it (so a shell sees `130` for Ctrl-C).
//!
//! Only the `adp-cli` binary installs this ([`install`] in `main`); a host process that
//! calls [`run`](crate::run) (the wheel's `adp-cli` command under Python) keeps its own
//! handlers, and its outputs' temporary files go when their [`Pending`] is dropped.
//!
//! [`Pending`]: crate::output::Pending

/// Starts a thread that waits for SIGINT, SIGTERM or SIGHUP, removes every temporary
/// output file ([`remove_temporary_files`](crate::output::remove_temporary_files)) and
/// ends the process with the signal's default action. A thread, not a handler, so it
/// works wherever the main thread is blocked (writing into a pipe, opening a FIFO).
pub fn install() {
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM, SIGXFSZ};
        use signal_hook::iterator::Signals;
        // SIGXFSZ: an output past the file size limit (`ulimit -f`).
        let Ok(mut signals) = Signals::new([SIGINT, SIGTERM, SIGHUP, SIGXFSZ]) else {
            return;
        };
        let _ = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                if let Some(signal) = signals.forever().next() {
                    // Held until the process ends: no temporary file is created after.
                    let _held = crate::output::remove_temporary_files();
                    let _ = signal_hook::low_level::emulate_default_handler(signal);
                    std::process::exit(128 + signal);
                }
            });
    }
}
