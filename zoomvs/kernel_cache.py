"""numba's on-disk cache of the package's kernels, kept consistent with their sources.

numba keys a cached kernel on the stamp (mtime, size) of its own source file only: a kernel that calls
a kernel of another file (``control/pseudo_inverse.py`` calls ``control/qp.py``'s QR) keeps the callee's
old machine code when only the callee's file changes — stale numbers, or a crash. :func:`refresh` runs
when zoomvs is imported, before any kernel loads: if any source file of the package changed since the
caches were stamped, it drops every cached kernel (``__pycache__/*.nbi``, ``*.nbc``) and stamps the
sources anew; the kernels then compile once (a few seconds) and are cached again. An installed, unedited
package costs a stat of each source file per import.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

STAMP = "kernels.stamp"  #: in the package's __pycache__


def package_dirs() -> list[Path]:
    """The source folders of zoomvs and of zoomvs.control (``control/`` beside it in a checkout)."""
    here = Path(__file__).resolve().parent
    control = importlib.util.find_spec("zoomvs.control")
    locations = control.submodule_search_locations if control is not None else None
    return list(dict.fromkeys([here] + [Path(d).resolve() for d in locations or ()]))


def source_stamp(dirs: list[Path]) -> str:
    """A digest of (path, mtime, size) of every .py file under ``dirs``."""
    digest = hashlib.sha256()
    for folder in dirs:
        for path in sorted(folder.rglob("*.py")):
            st = path.stat()
            digest.update(f"{path}\0{st.st_mtime_ns}\0{st.st_size}\n".encode())
    return digest.hexdigest()


def refresh(dirs: list[Path] | None = None) -> bool:
    """Drop the cached kernels under ``dirs`` (default :func:`package_dirs`) if their sources changed since
    the last stamp; True if they were dropped. A folder that cannot be written is left alone (numba then
    caches elsewhere, or not at all)."""
    dirs = package_dirs() if dirs is None else dirs
    stamp_file = dirs[0] / "__pycache__" / STAMP
    stamp = source_stamp(dirs)
    try:
        if stamp_file.read_text() == stamp:
            return False
    except OSError:
        pass
    try:
        for folder in dirs:
            for cached in list(folder.rglob("__pycache__/*.nbi")) + list(folder.rglob("__pycache__/*.nbc")):
                cached.unlink(missing_ok=True)
        stamp_file.parent.mkdir(exist_ok=True)
        partial = stamp_file.with_name(f"{STAMP}.{os.getpid()}")
        partial.write_text(stamp)
        os.replace(partial, stamp_file)
    except OSError:
        return False
    return True
