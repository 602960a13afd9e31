"""numba for zoomvs's kernels: their on-disk cache in the user's cache directory, never in the package.

Every kernel module takes ``njit`` from here, so the first one imported sets numba's cache folder before
any kernel is decorated. The folder is named by a digest of every source file's (path, mtime, size):
numba keys a cached kernel on the stamp of its own source file only, so a kernel that calls another
file's kernel (``control/pseudo_inverse.py`` calls ``control/linalg.py``'s QR) would keep the callee's old
machine code after an edit to the callee alone. With the digest in the folder's name an edit anywhere
starts a fresh folder: nothing is deleted, an installed package is never written to, and an uninstall
leaves nothing behind in it. The folders may be removed at any time (``zoomvs.jit.KERNEL_CACHE`` is this one).

Setting ``numba.config.CACHE_DIR`` is numba's own switch (the ``NUMBA_CACHE_DIR`` variable); it holds for
every function decorated with ``cache=True`` after zoomvs's first kernel module is imported.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import tempfile
from pathlib import Path

import numba
import platformdirs



def source_dirs() -> list[Path]:
    """The source folders of zoomvs and of zoomvs.control (``control/`` beside the package in a checkout)."""
    control = importlib.util.find_spec("zoomvs.control")
    locations = control.submodule_search_locations if control is not None else None
    here = Path(__file__).resolve().parent
    return list(dict.fromkeys([here] + [Path(d).resolve() for d in locations or ()]))


def source_digest(dirs: list[Path]) -> str:
    """A digest of (path, mtime, size) of every .py file under ``dirs``, and of numba's version."""
    digest = hashlib.sha256(numba.__version__.encode())
    for folder in dirs:
        for path in sorted(folder.rglob("*.py")):
            st = path.stat()
            digest.update(f"{path}\0{st.st_mtime_ns}\0{st.st_size}\n".encode())
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def cache_dir(dirs: list[Path] | None = None, root: Path | None = None) -> Path | None:
    """The kernel cache folder of these sources: ``root`` (default the user's cache directory, then the
    temporary directory if that cannot be written) / kernels / digest; None if neither can be written."""
    digest = source_digest(source_dirs() if dirs is None else dirs)
    roots = [root] if root is not None else [Path(platformdirs.user_cache_dir("zoomvs")),
                                             Path(tempfile.gettempdir()) / f"zoomvs-{os.getuid()}"]
    for base in roots:
        folder = base / "kernels" / digest
        if _writable(folder):
            return folder
    return None


KERNEL_CACHE = cache_dir()  #: None where no cache folder can be written: the kernels then compile in every process
if KERNEL_CACHE is not None:
    # numba/core/config.py sets its settings through globals() at import: its type information has none
    numba.config.CACHE_DIR = str(KERNEL_CACHE)  # type: ignore[attr-defined]


def njit(*args, **options):
    """``numba.njit``, caching in :data:`KERNEL_CACHE` only (never numba's fallback, the package's __pycache__)."""
    if KERNEL_CACHE is None:
        options["cache"] = False
    return numba.njit(*args, **options)
