"""Strict CSV reading for importers: every error names the file and the line."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from edge.errors import InputDataError


def read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...] = ()
               ) -> tuple[list[str], list[tuple[int, dict[str, str]]]]:
    """Read a CSV with a header; return ``(columns, [(line_number, row), ...])``.

    ``required`` columns must all be in the header; columns outside
    ``required + optional`` are an error (a typo is not silently ignored).
    Blank lines are skipped.  Raises :class:`~edge.errors.InputDataError`
    naming ``path`` and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputDataError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{path}: cannot read it as UTF-8 text ({exc})") from None
    reader = csv.reader(text.splitlines())
    header = None
    rows: list[tuple[int, dict[str, str]]] = []
    for line_no, fields in enumerate(reader, 1):
        if not fields or all(not f.strip() for f in fields):
            continue
        fields = [f.strip() for f in fields]
        if header is None:
            header = fields
            missing = [c for c in required if c not in header]
            unknown = [c for c in header if c not in required + optional]
            if missing or unknown or len(set(header)) != len(header):
                want = ",".join(required) + "".join(f"[,{c}]" for c in optional)
                raise InputDataError(
                    f"{path}:{line_no}: header {','.join(header)!r}; expected columns {want}"
                )
            continue
        if len(fields) != len(header):
            raise InputDataError(
                f"{path}:{line_no}: {len(fields)} fields, the header has {len(header)}"
            )
        rows.append((line_no, dict(zip(header, fields, strict=True))))
    if header is None:
        raise InputDataError(f"{path}: the file is empty; expected a header and one row per frame")
    return header, rows


def number(path: Path, line_no: int, column: str, text: str) -> float:
    """``text`` as a finite float, or an error naming the file, line and column."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise InputDataError(f"{path}:{line_no}: {column} {text!r} is not a finite number")
    return v


def increasing(path: Path, rows: list[tuple[int, float]], column: str, strict: bool) -> None:
    """Check ``(line_no, value)`` pairs increase (strictly if ``strict``)."""
    for (_, a), (line_no, b) in zip(rows, rows[1:], strict=False):
        if b < a or (strict and b == a):
            raise InputDataError(
                f"{path}:{line_no}: {column} {b!r} is not after the previous row's {a!r}; "
                f"{column} must {'increase' if strict else 'not decrease'}"
            )
