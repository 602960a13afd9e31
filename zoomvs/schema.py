"""Validation of TOML data against a declared schema: section -> key -> (check, default).

A check is ``check(value, where) -> value`` and raises :class:`~zoomvs.errors.ConfigError` with a
message that starts with ``where`` (the file and the key). Shared by experiment and robot files.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError

Check = Callable[[Any, str], Any]
REQUIRED = object()  #: default of a key that must be given


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def number(positive: bool = False, non_negative: bool = False, maximum: float | None = None) -> Callable[[Any, str], float]:
    """A finite number (NaN and ±inf are refused), optionally > 0, ≥ 0 or ≤ ``maximum``."""
    def check(value: Any, where: str) -> float:
        if not _is_number(value):
            raise ConfigError(f"{where} must be a number (got {value!r})")
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be a finite number (got {value!r})")
        if maximum is not None and value > maximum:
            raise ConfigError(f"{where} must be at most {maximum:g} (got {value!r})")
        if positive and not value > 0:
            raise ConfigError(f"{where} must be positive (got {value!r})")
        if non_negative and value < 0:
            raise ConfigError(f"{where} must be non-negative (got {value!r})")
        return float(value)
    return check


def integer(allowed: tuple[int, ...] | None = None, non_negative: bool = False) -> Callable[[Any, str], int]:
    def check(value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer (got {value!r})")
        if non_negative and value < 0:
            raise ConfigError(f"{where} must be a non-negative integer (got {value!r})")
        if allowed is not None and value not in allowed:
            raise ConfigError(f"{where} must be one of {', '.join(map(str, allowed))} (got {value!r})")
        return value
    return check


def choice(allowed: tuple[str, ...]) -> Callable[[Any, str], str]:
    def check(value: Any, where: str) -> str:
        if value not in allowed:
            raise ConfigError(f"{where} = {value!r} is not allowed; allowed: {', '.join(allowed)}")
        return value
    return check


def string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string (got {value!r})")
    return value


def vector(length: int | None, positive: bool = False) -> Callable[[Any, str], np.ndarray]:
    """A list of finite numbers (of ``length`` if given), optionally all > 0."""
    def check(value: Any, where: str) -> np.ndarray:
        ok = isinstance(value, list) and all(_is_number(x) for x in value)
        if not ok or (length is not None and len(value) != length):
            size = f"{length} numbers" if length else "a list of numbers"
            raise ConfigError(f"{where} must be {size} (got {value!r})")
        if not all(math.isfinite(x) for x in value):
            raise ConfigError(f"{where} must be finite numbers (got {value!r})")
        array = np.array(value, dtype=float)
        if positive and np.any(array <= 0):
            raise ConfigError(f"{where} must be positive (got {value!r})")
        return array
    return check


def boolean(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where} must be true or false (got {value!r})")
    return value


def string_list(value: Any, where: str) -> list[str]:
    if not (isinstance(value, list) and all(isinstance(x, str) for x in value)):
        raise ConfigError(f"{where} must be a list of strings (got {value!r})")
    return value


def validate_table(given: dict[str, Any], schema: dict[str, tuple[Check, Any]], path: Path, prefix: str,
                   table: str) -> dict[str, Any]:
    """One table's keys checked against its schema (key -> (check, default)), defaults filled in; keys are
    named ``prefix.key`` in messages (``key`` if prefix is empty) and ``table`` names where they belong."""
    for key in given:
        if key not in schema:
            raise ConfigError(f"{path}: unknown key '{f'{prefix}.{key}' if prefix else key}'; allowed in {table}: "
                              f"{', '.join(schema)}")
    values = {}
    for key, (check, default) in schema.items():
        name = f"{prefix}.{key}" if prefix else key
        if key in given:
            values[key] = check(given[key], f"{path}: {name}")
        elif default is REQUIRED:
            raise ConfigError(f"{path}: missing key '{name}'")
        else:
            values[key] = default
    return values


def validate(data: dict[str, Any], path: Path, schema_by_section: dict[str, dict[str, tuple[Check, Any]]]) -> dict[str, dict[str, Any]]:
    """Check every key against a schema (section -> key -> (check, default)); return section -> key ->
    value with defaults filled in. Top-level keys live in section ""."""
    sections = [k for k, v in data.items() if isinstance(v, dict)]
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    out: dict[str, dict[str, Any]] = {}
    for section in [""] + sections:
        if section not in schema_by_section:
            raise ConfigError(f"{path}: unknown section [{section}]; allowed: {', '.join(s for s in schema_by_section if s)}")
        out[section] = validate_table(top if section == "" else data[section], schema_by_section[section], path,
                                      section, f"[{section or 'top level'}]")
    for section, schema in schema_by_section.items():
        if section not in out:
            if any(default is REQUIRED for _, default in schema.values()):
                raise ConfigError(f"{path}: missing section [{section}]")
            out[section] = {key: default for key, (_, default) in schema.items()}
    return out


def check_settings(settings: dict[str, dict[str, Any]], schema_by_section: dict[str, dict[str, tuple[Check, Any]]],
                   label: str) -> dict[str, dict[str, Any]]:
    """Keys set from outside a file (section -> key -> value, such as the command line's ``--set``) checked
    one by one against a schema, each named ``label SECTION.KEY`` in the messages; returned as given (the
    file's validation then sees them as its own keys)."""
    for section, values in settings.items():
        if not section or section not in schema_by_section:
            raise ConfigError(f"{label} {section}.{next(iter(values))}: unknown section [{section}]; allowed: "
                              f"{', '.join(s for s in schema_by_section if s)}")
        schema = schema_by_section[section]
        for key, value in values.items():
            if key not in schema:
                raise ConfigError(f"{label} {section}.{key}: unknown key; allowed in [{section}]: {', '.join(schema)}")
            schema[key][0](value, f"{label} {section}.{key}")
    return settings
