"""One line on stderr when numba starts compiling in this process: what keeps a first run waiting.

The kernels are compiled for the machine on their first call and cached on disk; later runs load them
(≈ 0.3 s). numba signals each compilation (its ``numba:compile`` event, on a cache miss only), so the line
is printed exactly when compiling happens: on a first run, or after the sources changed.
"""

from __future__ import annotations

import sys
from typing import TextIO

from numba.core import event

MESSAGE = "zoomvs: compiling the numerical kernels for this machine, once (about 15 s; later runs load them)…"


class _Notice(event.Listener):
    """Prints :data:`MESSAGE` at the first compilation after it is armed. It stays registered (numba's
    broadcast iterates over the listeners as it calls them), and a stream that cannot be written is
    passed over: a notice never stops a compilation."""

    def __init__(self) -> None:
        self.stream: TextIO | None = None  #: None: sys.stderr as it is when the line is printed
        self.armed = False

    def on_start(self, ev: event.Event) -> None:
        if self.armed:
            self.armed = False
            try:
                print(MESSAGE, file=self.stream or sys.stderr, flush=True)
            except (OSError, ValueError):  # closed or broken
                pass

    def on_end(self, ev: event.Event) -> None:
        pass


_NOTICE = _Notice()
event.register("numba:compile", _NOTICE)


def announce_compilation(stream: TextIO | None = None) -> None:
    """Print :data:`MESSAGE` to ``stream`` when numba next compiles something in this process; by default
    to stderr where it is a terminal (someone is waiting; a log or a pipe gets no such line)."""
    if stream is None and not sys.stderr.isatty():
        return
    _NOTICE.stream, _NOTICE.armed = stream, True
