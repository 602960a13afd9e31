"""Lint and types, as pyproject.toml configures them: ``ruff check`` is clean over the repository, and
mypy finds nothing in the public modules (the others are followed, their errors not reported: the
``ignore_errors`` override lists them by name, and every module is in one list or the other).

mypy cannot read setuptools' package-dir (``control/`` is installed as ``zoomvs.control``), so it runs
over a tree laid out as the install is: ``zoomvs/`` of symlinks to the checkout's files, plus a symlink
for each package that package-dir puts elsewhere. Neither tool's cache is written into the checkout.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

# Held to their hints in full; a package stands for all its modules (experiments and robots hold data only).
PUBLIC = ["zoomvs.servo", "zoomvs.sensing", "zoomvs.scenario", "zoomvs.simulation", "zoomvs.config", "zoomvs.metrics",
          "zoomvs.errors", "zoomvs.camera", "zoomvs.geometry", "zoomvs.zoom", "zoomvs.depth", "zoomvs.perception",
          "zoomvs.plant", "zoomvs.arm", "zoomvs.robot", "zoomvs.jit", "zoomvs.spaces", "zoomvs.control",
          "zoomvs.experiments", "zoomvs.robots"]


def installed_tree(where: Path) -> Path:
    """A folder holding ``zoomvs/`` as pyproject.toml's package-dir installs it, made of symlinks into the
    checkout."""
    package = where / "zoomvs"
    package.mkdir(parents=True)
    for entry in (ROOT / "zoomvs").iterdir():
        if entry.name != "__pycache__":
            (package / entry.name).symlink_to(entry)
    for name, folder in PYPROJECT["tool"]["setuptools"]["package-dir"].items():
        target = where.joinpath(*name.split("."))
        if not target.exists():
            target.symlink_to(ROOT / folder)
    return where


def modules(tree: Path) -> set[str]:
    """The dotted name of every module under ``tree/zoomvs`` (a package by its name)."""
    names = set()
    for folder, _, files in os.walk(tree / "zoomvs", followlinks=True):
        package = Path(folder).relative_to(tree).parts
        for file in files:
            if file.endswith(".py"):
                stem = file.removesuffix(".py")
                names.add(".".join(package if stem == "__init__" else (*package, stem)))
    return names


def ignored() -> set[str]:
    """The modules whose mypy errors are not reported (pyproject.toml's ``ignore_errors`` overrides)."""
    overrides = PYPROJECT["tool"]["mypy"].get("overrides", [])
    return {module for o in overrides if o.get("ignore_errors") for module in o["module"]}


def is_public(module: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in PUBLIC)


def test_every_module_is_either_checked_or_listed_as_not_yet(tmp_path: Path) -> None:
    found = modules(installed_tree(tmp_path))
    public = {m for m in found if is_public(m)}
    assert set(PUBLIC) <= found
    assert public.isdisjoint(ignored()), "a public module has its errors ignored"
    assert found - public == ignored(), "pyproject.toml's ignore_errors list is not the non-public modules"


@pytest.mark.slow
def test_ruff_finds_nothing() -> None:
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", str(ROOT)],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
def test_mypy_finds_nothing_in_the_public_modules(tmp_path: Path) -> None:
    tree = installed_tree(tmp_path / "tree")
    packages = [arg for module in PUBLIC for arg in ("-p", module)]
    done = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
                           "--cache-dir", str(tmp_path / "mypy-cache"), *packages],
                          cwd=tree, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
