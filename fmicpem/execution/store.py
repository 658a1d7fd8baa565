"""The study folder: one SQLite row per finished run, committed at once, and time series of chosen runs.

Layout: ``<folder>/runs.sqlite`` (WAL journal, ``synchronous=FULL``: a row that was committed survives a
SIGKILL of the batch and a crash of the machine) and ``<folder>/series/<label>-<key>.parquet`` (``.csv``
when neither pyarrow nor fastparquet is installed), written to a temporary name and renamed, before the
run's row is committed. Only the process that drives the batch writes; any process may read.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sqlite3
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fmicpem.atomic import atomic_path

if TYPE_CHECKING:
    import pandas as pd

COLUMNS = ("key", "index", "theta", "seed", "status", "reason", "indicators", "iterations", "wall_time",
           "started", "finished", "worker", "versions", "code")
JSON_COLUMNS = {"theta": "theta", "indicators": "indicator", "iterations": "iterations", "versions": "version"}
SERIES_FORMAT = "parquet" if any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")) else "csv"
_SCHEMA = ("CREATE TABLE IF NOT EXISTS runs (key TEXT PRIMARY KEY, \"index\" INTEGER, theta TEXT, seed INTEGER, "
           "status TEXT, reason TEXT, indicators TEXT, iterations TEXT, wall_time REAL, started TEXT, "
           "finished TEXT, worker TEXT, versions TEXT, code TEXT)")
#: ``code`` of the runs stored before fingerprints were kept.
UNRECORDED = "unrecorded"
#: Columns added after the first schema, with their types: a folder written before gets them (NULL in old rows).
_ADDED = {"code": "TEXT"}


class Store:
    """Results of a study's runs in ``folder`` (created if needed).

    code: fingerprint of the code that makes the runs recorded through this store, kept in each row's
    ``code`` column (None in rows of folders written before that column existed, which still open).
    """

    def __init__(self, folder: str | os.PathLike, code: str | None = None) -> None:
        self.folder = Path(folder)
        self.code = code
        self.folder.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.folder / "runs.sqlite", timeout=30)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(_SCHEMA)
        present = {name for _, name, *_ in self._db.execute("PRAGMA table_info(runs)")}
        for name, kind in _ADDED.items():
            if name not in present:
                self._db.execute(f'ALTER TABLE runs ADD COLUMN "{name}" {kind}')
        self._db.commit()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the database connection."""
        self._db.close()

    def record(self, row: dict) -> None:
        """Store one finished run (a row from :func:`fmicpem.execution.worker.execute`) and commit it.

        A ``series`` DataFrame in the row is saved first, labelled with the run's status; the row's ``code`` is
        the store's.
        """
        if row.get("series") is not None:
            self.save_series(row["key"], row["series"], row["status"])
        names = ", ".join(f'"{c}"' for c in COLUMNS)
        row = row | {"code": self.code}
        with self._db:
            self._db.execute(f"INSERT INTO runs ({names}) VALUES ({', '.join('?' * len(COLUMNS))})",
                             [row[c] for c in COLUMNS])

    def done(self) -> set[str]:
        """Keys of the runs already stored (whatever their status)."""
        return {key for (key,) in self._db.execute("SELECT key FROM runs")}

    def code_versions(self) -> dict[str, int]:
        """Number of stored runs per code fingerprint (:data:`UNRECORDED` for runs stored without one)."""
        return dict(self._db.execute("SELECT coalesce(code, ?) AS c, count(*) FROM runs GROUP BY c ORDER BY c",
                                     [UNRECORDED]))

    def records(self, keys: list[str] | None = None) -> list[dict[str, Any]]:
        """Stored runs with their JSON fields decoded, in ``keys`` order (all runs by index if None)."""
        names = ", ".join(f'"{c}"' for c in COLUMNS)
        rows = self._db.execute(f'SELECT {names} FROM runs ORDER BY "index", key').fetchall()
        found = {row[0]: {c: json.loads(v) if c in JSON_COLUMNS else v for c, v in zip(COLUMNS, row)}
                 for row in rows}
        return list(found.values()) if keys is None else [found[k] for k in keys]

    def table(self) -> "pd.DataFrame":
        """One row per run: the plain columns, then ``theta.<i>``, ``indicator.<name>`` (nested dicts such as
        flags flattened to ``indicator.<name>.<flag>``), ``iterations.<name>`` and ``version.<package>``."""
        import pandas as pd

        records = self.records()
        plain = [c for c in COLUMNS if c not in JSON_COLUMNS]
        parts = [pd.DataFrame([[r[c] for c in plain] for r in records], columns=plain)]
        for column, prefix in JSON_COLUMNS.items():
            values = [dict(enumerate(r[column])) if column == "theta" else r[column] for r in records]
            parts.append(pd.json_normalize(values).add_prefix(f"{prefix}.") if records else pd.DataFrame())
        return pd.concat(parts, axis=1)

    def series_path(self, key: str, label: str) -> Path:
        """File of the time series of run ``key`` kept as ``label`` (e.g. "best", "unstable")."""
        return self.folder / "series" / f"{label}-{key}.{SERIES_FORMAT}"

    def save_series(self, key: str, frame: "pd.DataFrame", label: str) -> Path:
        """Write the time series of run ``key`` (atomically: a temporary file renamed)."""
        path = self.series_path(key, label)
        path.parent.mkdir(exist_ok=True)
        with atomic_path(path) as partial:
            if SERIES_FORMAT == "parquet":
                frame.to_parquet(partial)
            else:
                frame.to_csv(partial)
        return path

    def load_series(self, key: str, label: str) -> "pd.DataFrame":
        """Read back a time series written by :meth:`save_series`."""
        import pandas as pd

        path = self.series_path(key, label)
        return pd.read_parquet(path) if SERIES_FORMAT == "parquet" else pd.read_csv(path, index_col=0)
