"""The compiled kernels' cache: in the user's cache directory, one folder per state of the sources."""

import os
import subprocess
import sys

import numba
import pytest

from zoomvs import jit


def _tree(tmp_path):
    a, b = tmp_path / "zoomvs", tmp_path / "control"
    for folder in (a, b):
        folder.mkdir()
    (a / "camera.py").write_text("x = 1\n")
    (b / "qp.py").write_text("y = 2\n")
    return [a, b]


def test_an_edit_to_any_source_file_names_a_new_cache_folder(tmp_path):
    dirs = _tree(tmp_path)
    first = jit.cache_dir(dirs, root=tmp_path / "cache")
    assert first == jit.cache_dir(dirs, root=tmp_path / "cache") and first.is_dir()
    callee = dirs[1] / "qp.py"
    callee.write_text("y = 3\n")  # same size: the digest reads the mtime too
    os.utime(callee, ns=(1, 1))
    second = jit.cache_dir(dirs, root=tmp_path / "cache")
    assert second != first and second.parent == first.parent
    assert first.is_dir()  # nothing is deleted


def test_an_unwritable_root_gives_no_folder(tmp_path):
    root = tmp_path / "read-only"
    root.mkdir()
    root.chmod(0o555)
    try:
        if os.access(root, os.W_OK):  # root ignores the mode bits: a file where the folder should go
            root.chmod(0o755)
            root.rmdir()
            root.write_text("")
        assert jit.cache_dir(_tree(tmp_path), root=root) is None
    finally:
        root.chmod(0o755)


def test_the_sources_include_control():
    names = [d.name for d in jit.source_dirs()]
    assert names[0] == "zoomvs" and "control" in names


def test_kernels_cache_outside_the_package():
    assert jit.KERNEL_CACHE is not None
    assert numba.config.CACHE_DIR == str(jit.KERNEL_CACHE)
    for folder in jit.source_dirs():
        assert not jit.KERNEL_CACHE.is_relative_to(folder)


@pytest.mark.slow
def test_a_run_writes_no_file_inside_the_package(tmp_path):
    """A simulated run in a fresh cache folder compiles its kernels there and writes nothing in the package."""
    before = {p for d in jit.source_dirs() for p in d.rglob("*") if "__pycache__" in p.parts and p.suffix != ".pyc"}
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    code = ("from zoomvs.config import load_experiment; from zoomvs.simulation import simulate; "
            "from zoomvs import jit; sc = load_experiment('paper-sim2').scenario; sc.t_max = 0.05; simulate(sc); "
            "print(jit.KERNEL_CACHE)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    folder = out.stdout.strip()
    assert folder.startswith(str(tmp_path / "cache"))
    assert any(name.endswith(".nbi") for _, _, files in os.walk(folder) for name in files)
    after = {p for d in jit.source_dirs() for p in d.rglob("*") if "__pycache__" in p.parts and p.suffix != ".pyc"}
    assert after == before
