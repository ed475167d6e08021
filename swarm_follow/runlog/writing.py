"""Writing a run folder: :class:`RunFolder` (the directory, its JSON files and CSV logs) and
:class:`CsvLog` (a log written a row at a time that never raises into a flying node)."""

from __future__ import annotations

import csv
import json
import logging
import math
import numbers
import os
import re
import time
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    pass

from swarm_follow.closing import Closing
from swarm_follow.runlog.columns import Column, column_names

log = logging.getLogger("swarm_follow.runlog")

_NEEDS_QUOTING = re.compile(r'[,"\n]')
"""A cell :class:`csv.writer` would quote (minimal quoting, comma-separated, lines ended by "\\n")."""


def format_value(value: Any) -> str:
    """Compact text for a CSV cell: ints as ints, floats ``%.10g``, NaN/None/unformattable → ''.

    Python and numpy floats, ints and strings (nearly every cell of a node's log row) take a path of exact
    type checks; everything else goes through the abstract number types (:func:`_format_general`), with the
    same text."""
    kind = type(value)
    if kind is float or kind is np.float64:
        if value != value:  # NaN
            return ""
        if value == math.inf or value == -math.inf:
            return "inf" if value > 0 else "-inf"
        s = f"{float(value):.10g}"
        return "0" if s == "-0" else s
    if kind is int:
        return str(value)
    if kind is str:
        return value
    return _format_general(value)


def _format_general(value: Any) -> str:
    """:func:`format_value` for any value: bools, numpy scalars, enums, None, anything with a ``str``."""
    try:
        if value is None:
            return ""
        if isinstance(value, bool | np.bool_):
            return "1" if value else "0"
        if isinstance(value, numbers.Integral):
            return str(int(value))
        if isinstance(value, numbers.Real):
            f = float(value)
            if math.isnan(f):
                return ""
            if math.isinf(f):
                return "inf" if f > 0 else "-inf"
            s = f"{f:.10g}"
            return "0" if s == "-0" else s
        if isinstance(value, str):
            return value
        if hasattr(value, "name") and isinstance(value.name, str):  # enums
            return value.name.lower()
        return str(value)
    except Exception:
        return ""


class CsvLog(Closing):
    """A CSV file with a header, written a row at a time; flushed at least every ``flush_interval_s`` of
    wall time and on close. ``row()`` never raises for bad values (docs/design/runlog.md)."""

    def __init__(self, path: Path, columns: Sequence[Column | str], *, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.columns: list[str] = column_names(columns)
        if len(set(self.columns)) != len(self.columns):
            raise ValueError(f"{self.path}: duplicate column names")
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._file: TextIO | None = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(self.columns)
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = time.monotonic()
        self.rows_written = 0
        self.unknown_columns: set[str] = set()

    def row(self, **values: Any) -> None:
        """Write one row; missing columns are empty, unknown names are ignored (warned once each)."""
        if self._file is None:
            return
        cells = [""] * len(self.columns)
        index = self._index
        quote = False
        for key, value in values.items():
            i = index.get(key)
            if i is None:
                if key not in self.unknown_columns:
                    self.unknown_columns.add(key)
                    log.warning("%s: ignoring unknown column %r", self.path.name, key)
                continue
            kind = type(value)
            if kind is float and math.isfinite(value):  # format_value's float path, inline
                text = f"{value:.10g}"
                cells[i] = "0" if text == "-0" else text
            elif kind is int:
                cells[i] = str(value)
            else:
                text = format_value(value)
                cells[i] = text
                if kind is not float and _NEEDS_QUOTING.search(text):
                    quote = True
        try:
            if quote or len(cells) == 1:  # csv.writer quotes a lone empty cell
                self._writer.writerow(cells)
            else:  # nothing to quote: what csv.writer would write
                self._file.write(",".join(cells) + "\n")
            self.rows_written += 1
            now = time.monotonic()
            if now - self._last_flush_s >= self._flush_interval_s:
                self._file.flush()
                self._last_flush_s = now
        except (OSError, ValueError) as exc:  # disk full, closed file: log, never crash a flying node
            log.error("%s: cannot write row: %s", self.path, exc)

    def flush(self) -> None:
        if self._file is not None:
            try:
                self._file.flush()
            except OSError as exc:
                log.error("%s: cannot flush: %s", self.path, exc)

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            f, self._file = self._file, None
            try:
                f.close()
            except OSError as exc:
                log.error("%s: cannot close: %s", self.path, exc)

    @property
    def closed(self) -> bool:
        return self._file is None


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset | tuple):
        return list(obj)
    if hasattr(obj, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(obj)
    return str(obj)


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.floating) and not np.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _nan_to_none(obj.tolist())
    return obj


_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def check_writable_dir(directory: str | Path) -> None:
    """Create ``directory`` if needed and prove a file can be written in it; ``OSError`` with one clear
    line otherwise (an existing file, a read-only folder): checked before flying, not after."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise NotADirectoryError(f"{os.fspath(directory)!r} is an existing file, not a folder")
    try:
        prove_writable(directory)
    except OSError as exc:
        raise OSError(f"folder {os.fspath(directory)!r} is not writable: {exc.strerror or exc}") from None


def prove_writable(directory: Path) -> None:
    """Create ``directory`` if needed, then write and delete a probe file in it; any ``OSError`` propagates."""
    probe = directory / f".write-probe-{os.getpid()}"
    directory.mkdir(parents=True, exist_ok=True)
    probe.write_bytes(b"")
    probe.unlink()


class RunFolder(Closing):
    """A run's output directory.

    ``RunFolder(root, name)`` creates ``root/<UTC timestamp>_<name>/`` (``20261212T112400Z_linear``; a
    ``-2``, ``-3``... suffix if it exists); ``RunFolder(directory)`` (no name) uses ``directory`` itself,
    creating it if needed.
    """

    def __init__(self, root: str | Path, name: str | None = None) -> None:
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise NotADirectoryError(f"log folder {os.fspath(root)!r} is an existing file, not a folder")
        if name is None:
            self.directory = root
            self.directory.mkdir(parents=True, exist_ok=True)
        else:
            stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
            safe = _SAFE_NAME.sub("-", name).strip("-.") or "run"
            base = root / f"{stamp}_{safe}"
            candidate, k = base, 1
            while True:
                try:
                    candidate.mkdir(parents=True, exist_ok=False)
                    break
                except FileExistsError:
                    k += 1
                    candidate = base.with_name(f"{base.name}-{k}")
            self.directory = candidate
        self.logs: list[CsvLog] = []

    def path(self, filename: str) -> Path:
        """Path of a file in the run folder (a plain name, no directories)."""
        p = Path(filename)
        if p.is_absolute() or len(p.parts) != 1 or p.name in ("", ".", ".."):
            raise ValueError(f"run folder file name must be a plain name, got {filename!r}")
        return self.directory / p

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as indented JSON (NaN → null, numpy types converted), atomically."""
        target = self.path(name)
        text = json.dumps(_nan_to_none(_to_plain(obj)), indent=2, default=_json_default, allow_nan=False)
        tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
        tmp.write_text(text + "\n", encoding="utf-8")
        os.replace(tmp, target)
        return target

    def csv(self, name: str, columns: Sequence[Column | str], *, flush_interval_s: float = 1.0) -> CsvLog:
        """Open a new CSV log in the folder (closed by :meth:`close` if not before)."""
        log_ = CsvLog(self.path(name), columns, flush_interval_s=flush_interval_s)
        self.logs.append(log_)
        return log_

    def close(self) -> None:
        """Close every CSV log opened here."""
        for log_ in self.logs:
            log_.close()

    def __repr__(self) -> str:
        return f"RunFolder({str(self.directory)!r})"


def _to_plain(obj: Any) -> Any:
    """Round-trip through json with the default hook so nested numpy values are converted first."""
    return json.loads(json.dumps(obj, default=_json_default, allow_nan=True))
