"""Atomic file writes: a reader or a crash never sees a partial file, an existing file is only replaced
by a complete one, and a killed writer leaves nothing behind.

On Linux the data goes to an anonymous file in the target folder (``O_TMPFILE``: it has no name, and the
kernel frees it if the writer dies); once written and synced it gets a hidden name for an instant and is
renamed over the target. Where ``O_TMPFILE`` is not supported it is a named hidden temporary file
``.{name}.{pid}@{host}.{random}.tmp``; a writer killed there leaves it, and the next write of the same
target removes the temporaries whose writer (same host, that pid) is gone.
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import socket
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

#: errors of open(O_TMPFILE) that mean "not supported here" (EISDIR: a kernel that predates it)
_NO_TMPFILE = (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL)


@contextmanager
def atomic_write(path: str | Path, mode: str = "wb") -> Iterator[IO]:
    """Open a file to write ``path``'s new content (text modes in UTF-8); when the block ends without
    an exception it is synced and renamed over ``path``, with the usual permissions (0666 & ~umask).
    Stale temporaries of ``path`` left by killed writers are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    fd, named = _open_anonymous(path.parent), None
    if fd is None:
        fd, named = _open_named(path)
    try:
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
            if named is None:
                named = _link_anonymous(handle.fileno(), path)
        os.replace(named, path)
    except BaseException:
        if named is not None:
            Path(named).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, in UTF-8."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


def check_writable(path: str | Path) -> None:
    """Raise :class:`OSError` (its ``filename`` the culprit) unless :func:`atomic_write` could write
    ``path``: ``path`` must not be a folder, its nearest existing ancestor folder must be a folder in which
    a file can be created. Creates nothing that outlives the call (the probe is an anonymous file)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "it is a folder", str(path))
    folder = path.parent
    while not os.path.lexists(folder):
        folder = folder.parent
    if not folder.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "not a folder", str(folder))
    try:
        fd = _open_anonymous(folder)
        if fd is None:
            fd, named = _open_named(folder / path.name)  # a stale one would be removed by the next write
            os.unlink(named)
        os.close(fd)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(folder)) from None


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the named temporaries of ``path`` whose writer died (written on this host by a process that
    no longer exists); returns them."""
    path = Path(path)
    pattern = re.compile(re.escape(f".{path.name}.") + r"(\d{1,9})@(.+)\.[0-9a-z_]+\.tmp")
    host, removed = socket.gethostname(), []
    try:
        entries = list(os.scandir(path.parent))
    except FileNotFoundError:
        return removed
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match and match[2] == host and not _alive(int(match[1])):
            Path(entry.path).unlink(missing_ok=True)
            removed.append(Path(entry.path))
    return removed


def _temp_prefix(path: Path) -> str:
    """``.{name}.{pid}@{host}.``: what a stale temporary is recognised by."""
    return f".{path.name}.{os.getpid()}@{socket.gethostname()}."


def _open_anonymous(folder: Path) -> int | None:
    """A write descriptor of a new nameless file in ``folder`` (Linux ``O_TMPFILE``), or None where that
    is not supported (another OS, a file system without it, no /proc to give it a name later)."""
    flag = getattr(os, "O_TMPFILE", 0)
    if not flag or not os.path.isdir("/proc/self/fd"):
        return None
    try:
        return os.open(folder, flag | os.O_WRONLY | os.O_CLOEXEC, 0o666)  # the kernel applies the umask
    except OSError as exc:
        if exc.errno in _NO_TMPFILE:
            return None
        raise


def _link_anonymous(fd: int, path: Path) -> Path:
    """Give the anonymous file ``fd`` a unique hidden name beside ``path``: linkat(AT_SYMLINK_FOLLOW) of
    /proc/self/fd/N (a directory descriptor makes os.link call linkat with that flag, not link)."""
    proc = os.open("/proc/self/fd", os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        while True:
            named = path.parent / f"{_temp_prefix(path)}{secrets.token_hex(4)}.tmp"
            try:
                os.link(str(fd), named, src_dir_fd=proc, follow_symlinks=True)
                return named
            except FileExistsError:
                continue
    finally:
        os.close(proc)


def _open_named(path: Path) -> tuple[int, str]:
    """A new named hidden temporary beside ``path``, with the usual permissions (mkstemp makes 0600)."""
    fd, named = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)
    return fd, named


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (signal 0 checks without sending anything)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by someone else
        return True
    return True
