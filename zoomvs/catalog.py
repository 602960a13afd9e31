"""Shipped TOML files (experiments, sweeps, robots) found by name, any other file by path; an experiment's
``extends`` chain read as plain data (no model is built here, so listing them is fast)."""

from __future__ import annotations

import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import ConfigError

EXPERIMENTS = "zoomvs.experiments"  #: the data package of the shipped experiments (and of the sweeps, in sweeps/)


def folder(package: str, sub: str = "") -> Path:
    """The installed folder of a data package such as ``zoomvs.experiments`` (or its ``sub`` folder)."""
    return Path(str(resources.files(package))) / sub


def names(package: str, sub: str = "") -> list[str]:
    """The shipped TOML files of a data package (or of its ``sub`` folder), by name."""
    return sorted(p.stem for p in folder(package, sub).glob("*.toml"))


def is_path(name_or_path: str) -> bool:
    """Whether a name on the command line means a file (``*.toml`` or an existing path), not a shipped name."""
    path = Path(name_or_path)
    return path.suffix == ".toml" or path.exists()


def locate(name_or_path: str, package: str, what: str, sub: str = "") -> Path:
    """A TOML file given by path (``*.toml`` or an existing file) or by the name of a shipped one;
    ``what`` names the kind in the messages ("experiment", "robot")."""
    path = Path(name_or_path)
    if is_path(name_or_path):
        if path.is_dir():
            raise ConfigError(f"{what} file {name_or_path} is a directory, not a TOML file")
        if not path.is_file():
            raise ConfigError(f"{what} file {name_or_path} does not exist")
        return path
    shipped = folder(package, sub) / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ConfigError(f"unknown {what} {name_or_path!r}; known: {', '.join(names(package, sub))}")
    return shipped


def parse_value(text: str) -> Any:
    """A value as a TOML file spells it (``5``, ``0.5``, ``"moment"``, ``[1, 2]``, ``true``), or else the text
    itself: a bare word is a string."""
    try:
        data = tomllib.loads(f"value = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return data["value"] if list(data) == ["value"] else text


def read_toml(path: Path) -> dict[str, Any]:
    """The TOML data of ``path``; a ConfigError naming the file if it cannot be read, is not UTF-8 text
    or is not valid TOML."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
                          f"TOML files are UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc.strerror}") from None


def experiment_chain(path: Path) -> list[tuple[Path, dict[str, Any]]]:
    """An experiment file and the files it ``extends``, child first, each with its TOML data (``extends``
    removed). A parent is a file beside its child, else a shipped experiment or a path."""
    chain: list[tuple[Path, dict[str, Any]]] = []
    while True:
        if path.resolve() in [p.resolve() for p, _ in chain]:
            raise ConfigError(f"{path}: 'extends' makes a cycle ({' -> '.join(p.name for p, _ in chain)} -> {path.name})")
        data = read_toml(path)
        chain.append((path, data))
        parent = data.pop("extends", None)
        if parent is None:
            return chain
        if not isinstance(parent, str):
            raise ConfigError(f"{path}: 'extends' must be an experiment name or a file path")
        candidate = path.parent / parent
        path = candidate if candidate.suffix == ".toml" and candidate.is_file() else locate(parent, EXPERIMENTS, "experiment")


def read_experiment(path: Path) -> dict[str, Any]:
    """An experiment file's TOML data with its ``extends`` chain merged: a child's keys win, its sections
    are merged key by key, and a description is not inherited."""
    merged: dict[str, Any] = {}
    for _, data in reversed(experiment_chain(path)):
        merged.pop("description", None)
        for key, value in data.items():
            merged[key] = {**merged[key], **value} if isinstance(value, dict) and isinstance(merged.get(key), dict) else value
    return merged


def sweep_outline(path: Path) -> tuple[int, int, list[str]]:
    """A sweep file's number of variants (the product of its factors' lengths), of starts (its [starts]
    count or its [[start]] entries) and its base experiments, read as plain data for a listing (load the
    sweep to validate it)."""
    data = read_toml(path)
    factors = data.get("factors", {})
    variants = math.prod(len(values) for values in factors.values())
    starts = data["starts"]["count"] if "starts" in data else len(data.get("start", []))
    return variants, starts, factors.get("base", [data.get("base")])
