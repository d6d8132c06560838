"""The table helper: number cells, Markdown tables and CSV text (exact strings)."""

from __future__ import annotations

import math

import pytest

from pinadapt.tables import csv_text, markdown_table, num, nums, separator


@pytest.mark.parametrize(
    ("x", "kw", "cell"),
    [
        (None, {}, "-"),
        (math.nan, {}, "nan"),
        (math.nan, {"nan": "-"}, "-"),
        (math.inf, {}, "inf"),
        (-math.inf, {}, "-inf"),
        (-math.inf, {"inf": "inf (diverged)"}, "inf (diverged)"),
        (1.23456, {"spec": ".3g"}, "1.23"),
        (12345, {"spec": ".3g"}, "1.23e+04"),
        (12345, {"spec": ".3g", "plain_ints": True}, "12345"),
        (2.0, {"spec": ".4f"}, "2.0000"),
    ],
)
def test_num(x, kw, cell):
    assert num(x, **kw) == cell


def test_nums_joins_cells():
    assert nums([1.0, math.nan], ".1f", inf="-") == "1.0 nan"


def test_separator_and_table():
    assert separator("l r") == "|---|---:|"
    assert separator("r", 3) == "|---:|---:|---:|"
    with pytest.raises(ValueError, match="alignment"):
        separator("x")
    assert markdown_table(["a", "b"], [[1, ""]], align="l r") == "| a | b |\n|---|---:|\n| 1 |  |"


def test_csv_text_quotes_and_ends_lines_with_newline():
    assert csv_text(["a", "b"], [["x,y", 1]]) == 'a,b\n"x,y",1\n'
