"""SIGTERM as an exception: the CLI and the meshcat replay server exit through the cleanup of open files
and servers (context managers) when terminated. No heavy import: ``zoomvs list`` installs it too."""

from __future__ import annotations

import signal


def raise_on_sigterm() -> None:
    """Make SIGTERM raise SystemExit(128 + 15) (exit status 143)."""
    def handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
