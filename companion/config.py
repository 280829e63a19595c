"""Typed, validated access to TOML files in params/.

Every error names the file, the dotted key and what was expected, so a user
who mistypes a value or forgets a key knows exactly what to fix. Unknown keys
are errors too: a typo must not silently fall back to a default.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Iterable

from .errors import CompanionError

PARAMS_DIR = Path(__file__).resolve().parent.parent / "params"


class ConfigError(CompanionError, ValueError):
    """A configuration file is missing, unreadable or holds a bad value."""


def params_path(*parts: str) -> Path:
    """Path of a file shipped in params/."""
    return PARAMS_DIR.joinpath(*parts)


def resolve(base: Path, value: str) -> Path:
    """A path named in a config file: absolute, relative to that file, or in params/."""
    p = Path(value)
    if p.is_absolute():
        return p
    for candidate in (Path(base).parent / p, params_path(value)):
        if candidate.exists():
            return candidate
    return params_path(value)


def load_toml(path: str | Path) -> "Section":
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (TOML expected)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    return Section(data, str(path), "")


class Section:
    """One table of a TOML file. Reading a key marks it as used; `done()` then
    rejects any key that nobody read (a typo or a key from another version)."""

    def __init__(self, data: dict[str, Any], file: str, prefix: str):
        self._data = data
        self.file = file
        self.prefix = prefix
        self._used: set[str] = set()

    # -- helpers ---------------------------------------------------------
    def key_name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.file}: key '{self.key_name(key)}': {message}")

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data.keys())

    def tables(self) -> list[str]:
        """The keys that hold a table of their own ([this.key])."""
        return [k for k, v in self._data.items() if isinstance(v, dict)]

    def _get(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key not in self._data:
            if default is _REQUIRED:
                raise self.error(key, "missing (required)")
            return default
        return self._data[key]

    # -- typed getters -----------------------------------------------------
    def number(self, key: str, default: Any = None, *, min: float | None = None,
               max: float | None = None, required: bool = False) -> float:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {value}")
        return value

    def integer(self, key: str, default: Any = None, *, min: int | None = None,
                max: int | None = None, required: bool = False) -> int:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {value}")
        return value

    def string(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None,
               required: bool = False) -> str:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in set(choices):
            raise self.error(key, f"must be one of {sorted(choices)}, got {value!r}")
        return value

    def strings(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None,
                required: bool = False) -> list[str]:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"expected a list of strings, got {value!r}")
        bad = [v for v in value if choices is not None and v not in set(choices)]
        if bad:
            raise self.error(key, f"{bad[0]!r} is not one of {sorted(choices)}")
        return list(value)

    def get_list(self, key: str, default: Any = None, *, required: bool = False) -> list:
        """A raw list (the caller checks its shape and names the key on error)."""
        value = self._get(key, _REQUIRED if required or default is None else default)
        if not isinstance(value, list):
            raise self.error(key, f"expected a list, got {value!r}")
        return value

    def icao(self, key: str) -> int | None:
        """A 24-bit ICAO address written in hex ('A1B2C3'); None when absent or empty."""
        text = self.string(key, "")
        if not text:
            return None
        try:
            value = int(text, 16)
        except ValueError:
            raise self.error(key, f"expected a 24-bit hex address like 'A1B2C3', got {text!r}") from None
        if not 0 < value <= 0xFFFFFF:
            raise self.error(key, f"must be a 24-bit address (1..FFFFFF), got {text!r}")
        return value

    def boolean(self, key: str, default: Any = None, *, required: bool = False) -> bool:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def numbers(self, key: str, default: Any = None, *, length: int | None = None,
                min_length: int = 1, required: bool = False) -> tuple[float, ...]:
        value = self._get(key, _REQUIRED if required or default is None else default)
        if not isinstance(value, list) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise self.error(key, f"expected a list of numbers, got {value!r}")
        if any(not math.isfinite(float(v)) for v in value):
            raise self.error(key, f"expected finite numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        if len(value) < min_length:
            raise self.error(key, f"expected at least {min_length} numbers, got {len(value)}")
        return tuple(float(v) for v in value)

    def range(self, key: str, default: Any = None, *, min: float | None = None, max: float | None = None,
              required: bool = False) -> tuple[float, float]:
        lo, hi = self.numbers(key, default, length=2, required=required)
        if lo > hi:
            raise self.error(key, f"expected [low, high] with low <= high, got {[lo, hi]}")
        if min is not None and lo < min:
            raise self.error(key, f"values must be >= {min}, got {[lo, hi]}")
        if max is not None and hi > max:
            raise self.error(key, f"values must be <= {max}, got {[lo, hi]}")
        return lo, hi

    def section(self, key: str, *, required: bool = True) -> "Section":
        value = self._get(key, _REQUIRED if required else {})
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table ([{self.key_name(key)}]), got {value!r}")
        return Section(value, self.file, self.key_name(key))

    def sections(self, key: str) -> list["Section"]:
        """An array of tables ([[key]])."""
        value = self._get(key, _REQUIRED)
        if not isinstance(value, list) or not value or not all(isinstance(v, dict) for v in value):
            raise self.error(key, f"expected one or more [[{self.key_name(key)}]] tables")
        return [Section(v, self.file, f"{self.key_name(key)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        unknown = [k for k in self._data if k not in self._used]
        if unknown:
            raise self.error(unknown[0], "unknown key (misspelt, or not used by this version)")


_REQUIRED = object()
