"""The real-loop study (API, table, figure, command) and the docs' example.

Tolerances: without effects the two plants' max errors agree to 1e-9 relative (as in ``test_mujoco_plant.py``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from pinadapt.cli import main
from pinadapt.real_loop import REAL_LOOP_VARIANTS, plot_real_loop, real_loop_cases, real_loop_markdown, real_loop_study

pytest.importorskip("mujoco")

DOC = Path(__file__).resolve().parents[1] / "docs" / "real_loop.md"


@pytest.fixture(scope="module")
def rows():
    cases = [c for c in real_loop_cases() if c.key in ("none", "delay1")]
    return real_loop_study(periods=(5e-3,), variants=REAL_LOOP_VARIANTS[:1], cases=cases)


def test_rows_cover_plants_and_cases(rows):
    assert [(r["plant"], r["case_key"]) for r in rows] == [
        ("pinocchio", "none"), ("pinocchio", "delay1"), ("mujoco", "none"), ("mujoco", "delay1")
    ]  # fmt: skip
    by = {(r["plant"], r["case_key"]): r for r in rows}
    for case in ("none", "delay1"):
        a, b = by["pinocchio", case]["max_error_deg"], by["mujoco", case]["max_error_deg"]
        np.testing.assert_allclose(b, a, rtol=1e-9)
    assert by["pinocchio", "delay1"]["max_error_deg"] != by["pinocchio", "none"]["max_error_deg"]


def test_markdown_and_figure(rows, tmp_path):
    md = real_loop_markdown(rows)
    assert "### T = 5 ms" in md and "| delay 1 | pd |" in md and "mujoco: max error deg" in md
    plot_real_loop(rows, tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cases_take_the_preset_values():
    cases = {c.key: c.overrides for c in real_loop_cases(lag=0.003)}
    assert cases["lag"] == {"actuator_lag": 0.003} and cases["puma560-delay1"] == {"effects": "puma560", "delay": 1}
    assert cases["viscous"]["viscous"][0] == pytest.approx(5.80, abs=0.01)


def test_command_writes_its_files(tmp_path, capsys):
    out = tmp_path / "rl"
    argv = ["real-loop", "--out", str(out), "--periods", "0.005", "--variants", "pd", "--cases", "none", "--quiet"]
    assert main([*argv, "--plants", "pinocchio"]) == 0
    assert {p.name for p in out.iterdir()} == {"real_loop.json", "real_loop.md", "real_loop.png"}
    data = json.loads((out / "real_loop.json").read_text())
    assert len(data["rows"]) == 1 and data["command"].startswith("pinadapt real-loop")
    assert "| none | pd |" in capsys.readouterr().out


def test_docs_example_runs():
    """The first Python block of docs/real_loop.md runs as written."""
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    scope: dict = {}
    exec(compile(code, str(DOC), "exec"), scope)
    assert scope["m"].saturated_steps > 0  # the preset's friction saturates joint 1 (see the docs)


def test_the_papers_controller_runs_on_replicas_and_at_5_ms_they_agree():
    """With ``replicas`` the paper's controller runs with the start moved by 0 and +1 ulp; at T = 5 ms its loop
    damps the rounding (docs/rounding.md), so the table shows single numbers, and the note says what the rows are."""
    deg = next(v for v in REAL_LOOP_VARIANTS if v.key == "adaptive-deg")
    none = [c for c in real_loop_cases() if c.key == "none"]
    (row,) = real_loop_study(periods=(5e-3,), variants=[deg], cases=none, plants=("pinocchio",), replicas=2)
    assert row["replica_offsets"] == [0, 1] and len(row["replicas"]) == 2
    np.testing.assert_allclose(row["replicas"][1]["max_error_deg"], row["max_error_deg"], rtol=1e-3)
    md = real_loop_markdown([row])
    assert "are 2 replicas" in md
    (line,) = [x for x in md.splitlines() if x.startswith("| none | adaptive (deg) |")]
    cells = [c.strip() for c in line.split("|")[3:-1]]  # max errors, peak torques, saturated steps, diverged
    assert len(cells[0].split()) == 3 and "(" not in "".join(cells), line  # one number each (0.2056 0.1137 1.098)
