"""Harness of the hostile-input tests: a bad input is refused with one line ``zoomvs: error: …`` that
names the problem, exit status 2, no traceback, and no file left behind (nor any file changed)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file below ``folder`` (relative path -> (size, mtime_ns)), hidden ones included."""
    files = {}
    for root, _, names in os.walk(folder):
        for name in names:
            path = Path(root) / name
            stat = path.stat()
            files[str(path.relative_to(folder))] = (stat.st_size, stat.st_mtime_ns)
    return files


def zoomvs(args: list[str], cwd: Path, timeout: float = 300.0, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``python -m zoomvs ARGS`` in ``cwd``: exit codes, stderr and files are those a user sees."""
    return subprocess.run([sys.executable, "-m", "zoomvs", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})}, stdin=subprocess.DEVNULL)


def refused(args: list[str], cwd: Path, message: str, status: int = 2, timeout: float = 300.0) -> str:
    """Run ``zoomvs ARGS`` in ``cwd`` and check that it is refused: exit ``status``, stderr one line
    ``zoomvs: error: …`` containing ``message``, no traceback, and the files below ``cwd`` unchanged.
    Returns the error line."""
    before = snapshot(cwd)
    result = zoomvs(args, cwd, timeout)
    err = result.stderr.strip()
    assert result.returncode == status, (result.returncode, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    assert len(err.splitlines()) == 1 and err.startswith("zoomvs: error: "), err[-2000:]
    assert message in err, err
    assert snapshot(cwd) == before, f"files changed: {set(snapshot(cwd)) ^ set(before)}"
    return err
