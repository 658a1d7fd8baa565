"""Typed access to the tables of a study file, with one-line errors naming the file and the field."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, NoReturn

_MISSING = object()
_NAMES = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
          dict: "a table"}


class StudyError(ValueError):
    """An invalid study file or study use; the one-line message names the file and the field."""


def read_toml(path: Path, what: str) -> dict:
    """The TOML file ``path`` (a ``what``, e.g. "study file", for the message); StudyError if it cannot be read."""
    try:
        return tomllib.loads(path.read_text())
    except OSError as error:
        raise StudyError(f"{path}: cannot read the {what}: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path}: not valid TOML: {error}") from None


class Table:
    """One TOML table: ``where`` is its dotted location ("" for the top level) in ``file``.

    :meth:`get` reads a key, :meth:`finish` rejects the keys never read (typos are errors, not ignored).
    """

    def __init__(self, data: dict, where: str, file: Path | str):
        self.data, self.where, self.file = data, where, file
        self._read: set[str] = set()

    def field(self, key: str) -> str:
        """Dotted name of ``key`` in this table, e.g. ``theta[1].chain``."""
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str | None, message: str) -> NoReturn:
        """Raise ``StudyError("file: field: message")`` (the table itself when ``key`` is None)."""
        raise StudyError(f"{self.file}: {self.field(key) if key else self.where}: {message}")

    def has(self, key: str) -> bool:
        """Whether ``key`` is given (does not count as read)."""
        return key in self.data

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = _MISSING) -> Any:
        """The value of ``key``, of type ``kind`` (an int is accepted for float); ``default`` if absent."""
        self._read.add(key)
        if key not in self.data:
            if default is _MISSING:
                self.fail(key, "missing")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            self.fail(key, f"must be {' or '.join(_NAMES.get(k, k.__name__) for k in kinds)}, got {value!r}")
        return value

    def table(self, key: str, default: Any = _MISSING) -> Table:
        """The sub-table ``key``."""
        return Table(self.get(key, dict, default), self.field(key), self.file)

    def tables(self, key: str, default: Any = _MISSING) -> list[Table]:
        """The array of tables ``key`` (``[[key]]``), at least one entry unless a ``default`` is given."""
        items = self.get(key, list, default)
        if default is _MISSING and not items:
            self.fail(key, "needs at least one entry")
        if not all(isinstance(item, dict) for item in items):
            self.fail(key, "must be an array of tables ([[...]] entries)")
        return [Table(item, f"{self.field(key)}[{i}]", self.file) for i, item in enumerate(items)]

    def finish(self) -> None:
        """Raise for the first key that was never read."""
        for key in self.data:
            if key not in self._read:
                self.fail(key, "unknown field")
