"""Numbers as table cells, Markdown tables and CSV text: the one place every command's tables are written.

>>> print(markdown_table(["controller", "max error [deg]"], [["pd", num(24.578, ".4f")]], align="l r"))
| controller | max error [deg] |
|---|---:|
| pd | 24.5780 |
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from typing import Any


def num(
    x: float | int | None,
    spec: str = ".3g",
    *,
    none: str = "-",
    nan: str = "nan",
    inf: str | None = None,
    plain_ints: bool = False,
) -> str:
    """One number as a table cell.

    Parameters
    ----------
    x : float, int or None
        The value.
    spec : str
        Its :func:`format` specification (``".4f"``, ``".3g"``, ...).
    none : str
        The cell for None.
    nan : str
        The cell for NaN.
    inf : str or None
        The cell for an infinity of either sign; None formats it (``inf``, ``-inf``).
    plain_ints : bool
        Write a value that is not a float (an int) with ``str``, unformatted.

    Returns
    -------
    str
        The cell's text.
    """
    if x is None:
        return none
    if not isinstance(x, float):
        if plain_ints:
            return str(x)
        if isinstance(x, int):
            return format(x, spec)
        x = float(x)
    if math.isnan(x):
        return nan
    if math.isinf(x) and inf is not None:
        return inf
    return format(x, spec)


def nums(xs: Iterable[float | None], spec: str = ".3g", *, sep: str = " ", **cell: Any) -> str:
    """Several numbers in one cell, separated by ``sep`` (keywords as in :func:`num`)."""
    return sep.join(num(x, spec, **cell) for x in xs)


def separator(align: str | Sequence[str], columns: int | None = None) -> str:
    """The Markdown separator line of a table.

    Parameters
    ----------
    align : str or sequence of str
        One letter per column, ``l`` (``---``) or ``r`` (``---:``), as a sequence or a space-separated string;
        a single letter applies to every column.
    columns : int, optional
        The number of columns (needed when ``align`` is a single letter).
    """
    letters = align.split() if isinstance(align, str) else list(align)
    if columns is not None and len(letters) == 1:
        letters = letters * columns
    if columns is not None and len(letters) != columns:
        raise ValueError(f"{len(letters)} alignments for {columns} columns")
    marks = {"l": "---", "r": "---:"}
    try:
        return "|" + "|".join(marks[a] for a in letters) + "|"
    except KeyError as exc:
        raise ValueError(f"alignment {exc.args[0]!r}: expected 'l' or 'r'") from None


def row(cells: Iterable[object]) -> str:
    """One Markdown table row."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[object]], align: str | Sequence[str] = "l") -> str:
    """A Markdown table: the header, the separator and one line per row (no trailing newline).

    Parameters
    ----------
    header : sequence of str
        The column titles.
    rows : iterable of sequences
        The cells of each row (already formatted; other objects are written with ``str``).
    align : str or sequence of str
        As in :func:`separator` (default: every column left-aligned).
    """
    lines = [row(header), separator(align, len(header))]
    lines += [row(r) for r in rows]
    return "\n".join(lines)


def csv_text(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """CSV text (``\\n`` line ends, the :mod:`csv` module's quoting) with a header line."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()
