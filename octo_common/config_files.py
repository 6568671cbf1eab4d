"""Parameter files: the machinery that reads them.

Every fact about the vehicle, the controller and the plant lives in a YAML file under
``params/`` (installed as the package ``octo_params``).  This module reads those files
and refuses anything it cannot trust with a :class:`ConfigError` that names the file,
the key and the reason in one line; command-line tools catch it, print that line and
exit with code 2.  The typed contents of each file are read by the modules beside it:
:mod:`octo_common.vehicle`, :mod:`octo_common.params`, :mod:`octo_common.sitl_config`.

Owns: YAML reading, typed key access with ranges (:class:`Section`), the error type.
Must not: know what any file means (no vehicle, controller or plant facts here).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

#: Lowest loop rate anything here may run at.
MIN_RATE_HZ = 50.0

EXIT_CONFIG_ERROR = 2


class ConfigError(Exception):
    """A parameter or scenario file that cannot be used.

    ``str(err)`` is the one line shown to the user: ``FILE: KEY: REASON``.
    """

    def __init__(self, file: str | Path, key: str, reason: str):
        self.file = str(file)
        self.key = key
        self.reason = reason
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(" ".join(f"{where}: {reason}".splitlines()))


def params_dir() -> Path:
    """The directory holding the shipped parameter files."""
    return Path(str(resources.files("octo_params")))


#: libyaml's parser where PyYAML was built with it (several times faster; every process
#: reads its parameter files at start), else the pure-Python one.
_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_SafeLoader):
    """YAML 1.1 reads ``1e-3`` (no dot) as a string; parameter files mean a number."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def read_yaml(path: str | Path) -> dict:
    """Read a YAML mapping, turning every failure into a :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "", "file not found") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "", "not UTF-8 text") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark is not None else "parse"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(path, line, f"invalid YAML: {problem}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        raise ConfigError(path, "parse", f"invalid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, "", "expected a mapping at the top level, "
                          f"got {type(data).__name__}")
    return data


class Section:
    """A YAML mapping being read: tracks the file and the dotted key path for errors,
    and refuses keys nobody asked for (a misspelt key must not be silently ignored)."""

    def __init__(self, data: Mapping, file: str | Path, prefix: str = ""):
        if not isinstance(data, Mapping):
            raise ConfigError(file, prefix or "(top)",
                              f"expected a mapping, got {type(data).__name__}")
        self.data = data
        self.file = file
        self.prefix = prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, reason: str) -> ConfigError:
        return ConfigError(self.file, self.key(name), reason)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                raise self.fail(name, "missing")
            return default
        return self.data[name]

    def section(self, name: str, required: bool = True) -> Section:
        value = self.raw(name, ... if required else {})
        if value is None:
            value = {}
        return Section(value, self.file, self.key(name))

    def number(self, name: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> float:
        value = self.raw(name, default)
        return self._check_number(name, value, lo, hi, lo_open, hi_open)

    def _check_number(self, name, value, lo, hi, lo_open, hi_open) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"expected a number, got {_describe(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise self.fail(name, "must be finite, got an integer too large") from None
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, got {value}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise self.fail(name, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
        if hi is not None and (value >= hi if hi_open else value > hi):
            raise self.fail(name, f"must be {'<' if hi_open else '<='} {hi:g}, got {value:g}")
        return value

    def integer(self, name: str, default: Any = ..., *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {_describe(value)}")
        if lo is not None and value < lo:
            raise self.fail(name, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.fail(name, f"must be <= {hi}, got {value}")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, name: str, default: Any = ..., *,
               choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def vector(self, name: str, length: int, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> tuple:
        value = self.raw(name, default)
        if not isinstance(value, (list, tuple)):
            raise self.fail(name, f"expected a list of {length} numbers, got {_describe(value)}")
        if len(value) != length:
            raise self.fail(name, f"expected {length} numbers, got {len(value)}")
        out = []
        for i, item in enumerate(value):
            out.append(self._check_number(f"{name}[{i}]", item, lo, hi, lo_open, hi_open))
        return tuple(out)

    def finish(self) -> None:
        """Refuse keys that were not read."""
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            raise self.fail(str(unknown[0]), "unknown key")


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, bool):
        return f"the boolean {value}"
    return type(value).__name__
