"""One line on stderr when numba starts compiling in this process: what keeps a first run waiting.

The kernels are compiled for the machine on their first call and cached on disk; later runs load them
(≈ 0.3 s). numba signals each compilation (its ``numba:compile`` event, on a cache miss only), so the line
is printed exactly when compiling happens: on a first run, or after the sources changed.
"""

from __future__ import annotations

import sys
from typing import TextIO

from numba.core import event

MESSAGE = "zoomvs: compiling the numerical kernels for this machine, once (about 10 s; later runs load them)…"


class _Notice(event.Listener):
    """Prints :data:`MESSAGE` at the first compilation (it stays registered: numba's broadcast iterates over
    the listeners as it calls them)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream, self.said = stream, False

    def on_start(self, ev: event.Event) -> None:
        if not self.said:
            self.said = True
            print(MESSAGE, file=self.stream, flush=True)

    def on_end(self, ev: event.Event) -> None:
        pass


def announce_compilation(stream: TextIO | None = None) -> None:
    """Print :data:`MESSAGE` to ``stream`` when numba first compiles something in this process; by default
    to stderr where it is a terminal (someone is waiting; a log or a pipe gets no such line)."""
    if stream is None:
        if not sys.stderr.isatty():
            return
        stream = sys.stderr
    event.register("numba:compile", _Notice(stream))
