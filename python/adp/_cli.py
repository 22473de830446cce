"""The wheel's ``adp-cli`` command: the Rust command line compiled into ``adp._adp``.

``adp-cli replay episode.mcap`` after ``pip install adp-py`` runs the same code as the
cargo-built binary (``adp_cli::run``): the same output on stdout and stderr, the same
exit codes, the same progress bar on a terminal. Signals end it as they end the binary
(the command owns its process): SIGINT gets its default action back and the binary's
signal thread is installed before the Rust code runs, so on SIGINT, SIGTERM or SIGHUP
the outputs' temporary files are removed and the process ends at once with the
signal's status.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import NoReturn, Optional

from adp._adp import cli_main, cli_signals

__all__ = ["main"]


def main(argv: Optional[list[str]] = None) -> NoReturn:
    """Runs ``adp-cli`` with ``argv`` (default: ``sys.argv``, the program's name first) and
    exits with its code."""
    args = list(sys.argv if argv is None else argv)
    if not args:
        args = ["adp-cli"]
    # What Python buffered so far goes out before the Rust code writes to the same files
    # (a stream is None when its descriptor was closed: `adp-cli … >&-`).
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        cli_signals()
    code = cli_main(args)
    sys.exit(code)


if __name__ == "__main__":
    main()
