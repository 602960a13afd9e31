"""The kernel cache guard: cached kernels are dropped when, and only when, a source file changed."""

import os

from zoomvs.kernel_cache import STAMP, package_dirs, refresh


def _tree(tmp_path):
    a, b = tmp_path / "zoomvs", tmp_path / "control"
    for folder in (a, b):
        (folder / "__pycache__").mkdir(parents=True)
    (a / "camera.py").write_text("x = 1\n")
    (b / "qp.py").write_text("y = 2\n")
    return [a, b]


def _cached(folder, name):
    for suffix in (".nbi", ".1.nbc"):
        (folder / "__pycache__" / f"{name}{suffix}").write_text("cache")


def test_unchanged_sources_keep_their_cache(tmp_path):
    dirs = _tree(tmp_path)
    assert refresh(dirs)  # no stamp yet
    _cached(dirs[1], "qp._householder-10.py311")
    assert not refresh(dirs)
    assert sorted(p.name for p in (dirs[1] / "__pycache__").iterdir()) == [
        "qp._householder-10.py311.1.nbc", "qp._householder-10.py311.nbi"]


def test_a_changed_callee_drops_every_cached_kernel(tmp_path):
    dirs = _tree(tmp_path)
    refresh(dirs)
    _cached(dirs[0], "camera._intrinsics-83.py311")
    _cached(dirs[1], "pseudo_inverse._full_rank_law-40.py311")
    callee = dirs[1] / "qp.py"
    callee.write_text("y = 3\n")  # same size: the stamp reads the mtime too
    os.utime(callee, ns=(1, 1))
    assert refresh(dirs)
    assert not list(tmp_path.rglob("*.nb?"))
    assert (dirs[0] / "__pycache__" / STAMP).exists()
    assert not refresh(dirs)


def test_the_package_folders_include_control():
    names = [d.name for d in package_dirs()]
    assert names[0] == "zoomvs" and "control" in names
