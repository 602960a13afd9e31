"""A meshcat server that listens on the loopback interface only, and ends with the process that started it.

meshcat's own ``meshcat-server`` binds its ZMQ socket to 127.0.0.1 but its web server to every
interface. This runs the same bridge with the web server bound to 127.0.0.1, prints one JSON line
``{"zmq_url": …, "web_url": …}`` on stdout, and serves until it is terminated, or, with ``--parent PID``,
until that process (its parent) dies, even by SIGKILL:

    python -m zoomvs.meshcat_server [--parent PID]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import sys
import threading
import time

from meshcat.servers.zmqserver import ZMQWebSocketBridge

LOOPBACK = "127.0.0.1"
PR_SET_PDEATHSIG = 1  #: <linux/prctl.h>
WATCH_INTERVAL = 0.5  #: s between two checks of the watchdog


class LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's ZMQ/websocket bridge with its HTTP server bound to 127.0.0.1."""

    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kwargs: listen(port, address=LOOPBACK, **kwargs)
        return app


def set_parent_death_signal(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent dies (prctl PR_SET_PDEATHSIG; the
    parent is the thread that started it). False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(PR_SET_PDEATHSIG, signum, 0, 0, 0) == 0


def exit_with_parent(parent: int, interval: float = WATCH_INTERVAL) -> None:
    """Terminate this process (SIGTERM) once ``parent`` is no longer its parent, i.e. it died and this
    process was re-parented: at once by Linux's parent-death signal, and on any system within
    ``interval`` s by a watchdog thread. The watchdog checks first thing, which closes the race with a
    parent that died before the signal was set."""
    set_parent_death_signal(signal.SIGTERM)
    threading.Thread(target=_watch_parent, args=(parent, interval), name="parent-watchdog", daemon=True).start()


def _watch_parent(parent: int, interval: float) -> None:
    while os.getppid() == parent:
        time.sleep(interval)
    os.kill(os.getpid(), signal.SIGTERM)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m zoomvs.meshcat_server", description=__doc__.splitlines()[0])
    parser.add_argument("--parent", type=int, metavar="PID", help="exit when this process, the parent, dies")
    args = parser.parse_args(argv)
    if args.parent is not None:
        exit_with_parent(args.parent)
    bridge = LoopbackBridge(host=LOOPBACK)
    print(json.dumps({"zmq_url": bridge.zmq_url, "web_url": bridge.web_url}), flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    sys.exit(0)


if __name__ == "__main__":
    main()
