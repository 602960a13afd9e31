"""Shipped TOML files (experiments, robots) found by name, any other file by path."""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import ConfigError


def folder(package: str, sub: str = "") -> Path:
    """The installed folder of a data package such as ``zoomvs.experiments`` (or its ``sub`` folder)."""
    return Path(str(resources.files(package))) / sub


def names(package: str, sub: str = "") -> list[str]:
    return sorted(p.stem for p in folder(package, sub).glob("*.toml"))


def locate(name_or_path: str, package: str, what: str, sub: str = "") -> Path:
    """A TOML file given by path (``*.toml`` or an existing file) or by the name of a shipped one;
    ``what`` names the kind in the messages ("experiment", "robot")."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            raise ConfigError(f"{what} file {name_or_path} is a directory, not a TOML file")
        if not path.is_file():
            raise ConfigError(f"{what} file {name_or_path} does not exist")
        return path
    shipped = folder(package, sub) / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ConfigError(f"unknown {what} {name_or_path!r}; known: {', '.join(names(package, sub))}")
    return shipped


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
