"""The live meshcat view: a loopback-only server process for the duration of one command.

:class:`MeshcatServer` starts ``python -m zoomvs.meshcat_server`` in its own process group, reads its
URLs, and on exit (normal, exception, Ctrl-C, or SIGTERM turned into SystemExit by the CLI) terminates
the whole group and waits for it, so no server is left behind on its ports.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from .errors import ZoomvsError


class ViewerError(ZoomvsError):
    """The meshcat server could not be started."""


class MeshcatServer:
    def __init__(self, timeout: float = 20.0) -> None:
        self.timeout = timeout
        self.process: subprocess.Popen | None = None
        self.zmq_url = self.web_url = ""

    def __enter__(self) -> "MeshcatServer":
        self.process = subprocess.Popen([sys.executable, "-m", "zoomvs.meshcat_server"], stdout=subprocess.PIPE,
                                        stderr=subprocess.DEVNULL, text=True, start_new_session=True)
        line = self.process.stdout.readline()
        try:
            urls = json.loads(line)
        except json.JSONDecodeError:
            self.close()
            raise ViewerError(f"the meshcat server did not start (it printed {line.strip()!r})") from None
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]
        return self

    def close(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        try:
            os.killpg(self.process.pid, signal.SIGTERM)
            self.process.wait(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        except ProcessLookupError:
            pass

    def __exit__(self, *exc) -> None:
        self.close()


def raise_on_sigterm() -> None:
    """Make SIGTERM raise SystemExit, so that context managers (the server) clean up."""
    def handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
