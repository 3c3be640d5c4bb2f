"""Reading TOML configuration with errors that name the file, the field and what is wrong."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import InputError


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; malformed TOML or a missing file raise :class:`InputError`.

    Notes
    -----
    Every TOML file of the project (task specs, vehicle parameters, gains, servo calibration) is read
    through :func:`load_toml` and its values taken with the ``get_*`` helpers, so a wrong file always
    gives one line such as ``paper_grasp.toml: [limits].speed_m_s must be a number, got 'fast'``.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a TOML file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (not UTF-8)") from None


def _where(source: str, table: str, key: str) -> str:
    return f"{source}: [{table}].{key}" if table else f"{source}: {key}"


def get_table(doc: Mapping[str, Any], table: str, source: str, *, required: bool = True) -> dict:
    """Return ``doc[table]`` (dotted names allowed) checking that it is a table."""
    node: Any = doc
    for part in table.split("."):
        if not isinstance(node, Mapping) or part not in node:
            if required:
                raise InputError(f"{source}: missing table [{table}]")
            return {}
        node = node[part]
    if not isinstance(node, Mapping):
        raise InputError(f"{source}: [{table}] must be a table, got {type(node).__name__}")
    return dict(node)


def get_float(
    tbl: Mapping[str, Any],
    key: str,
    source: str,
    table: str = "",
    *,
    default: float | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    strict_min: bool = False,
) -> float:
    """A finite number from a table; missing (without default), wrong type, NaN/inf or out of range
    raise :class:`InputError` naming the field."""
    where = _where(source, table, key)
    if key not in tbl:
        if default is None:
            raise InputError(f"{where} is missing")
        return float(default)
    value = tbl[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{where} must be finite, got {value}")
    if minimum is not None and (value <= minimum if strict_min else value < minimum):
        op = ">" if strict_min else ">="
        raise InputError(f"{where} must be {op} {minimum:g}, got {value:g}")
    if maximum is not None and value > maximum:
        raise InputError(f"{where} must be <= {maximum:g}, got {value:g}")
    return value


def get_str(
    tbl: Mapping[str, Any],
    key: str,
    source: str,
    table: str = "",
    *,
    default: str | None = None,
    choices: Sequence[str] | None = None,
) -> str:
    """A string from a table, optionally one of ``choices``."""
    where = _where(source, table, key)
    if key not in tbl:
        if default is None:
            raise InputError(f"{where} is missing")
        return default
    value = tbl[key]
    if not isinstance(value, str):
        raise InputError(f"{where} must be a string, got {value!r}")
    if choices is not None and value not in choices:
        raise InputError(f"{where} must be one of {', '.join(choices)}; got {value!r}")
    return value


def get_bool(tbl: Mapping[str, Any], key: str, source: str, table: str = "", *, default: bool) -> bool:
    """A boolean from a table."""
    if key not in tbl:
        return default
    value = tbl[key]
    if not isinstance(value, bool):
        raise InputError(f"{_where(source, table, key)} must be true or false, got {value!r}")
    return value


def get_vector(
    tbl: Mapping[str, Any],
    key: str,
    source: str,
    table: str = "",
    *,
    length: int | None = None,
    default: Sequence[float] | None = None,
) -> list[float]:
    """A list of finite numbers (optionally of fixed ``length``)."""
    where = _where(source, table, key)
    if key not in tbl:
        if default is None:
            raise InputError(f"{where} is missing")
        return [float(v) for v in default]
    value = tbl[key]
    if not isinstance(value, list | tuple):
        raise InputError(f"{where} must be a list of numbers, got {value!r}")
    out: list[float] = []
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise InputError(f"{where}[{i}] must be a number, got {item!r}")
        if not math.isfinite(float(item)):
            raise InputError(f"{where}[{i}] must be finite, got {item}")
        out.append(float(item))
    if length is not None and len(out) != length:
        raise InputError(f"{where} must have {length} numbers, got {len(out)}")
    return out
