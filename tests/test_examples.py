"""The README's Python example and the scripts in examples/ run (their output is checked for key lines)."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_has_a_python_example():
    assert _readme_blocks(), "README.md must show a ```python example"


@pytest.mark.parametrize("i", range(len(_readme_blocks())))
def test_readme_python_example_runs(i, capsys):
    code = _readme_blocks()[i]
    exec(compile(code, f"README.md:python-block-{i}", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    assert out.strip(), "the README example should print its result"


@pytest.mark.parametrize("name", ["compare_controllers.py", "identified_vs_analytic.py", "custom_urdf.py"])
def test_example_script_runs(name, capsys):
    runpy.run_path(str(ROOT / "examples" / name), run_name="__main__")
    out = capsys.readouterr().out
    assert "nan" not in out.lower()
    assert len(out.strip().splitlines()) >= 3


def test_reproduce_paper_example_writes_the_summary(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["reproduce_paper.py", str(tmp_path / "out")])
    runpy.run_path(str(ROOT / "examples" / "reproduce_paper.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "| **paper, PD** | 0.1858 0.3234 0.5214" in out
    assert (tmp_path / "out" / "table1.json").is_file()
    assert out.count("] ") >= 8  # one verdict line per claim


def test_watch_in_browser_example_writes_an_html_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.argv", ["watch_in_browser.py"])  # no --live: no server in the tests
    runpy.run_path(str(ROOT / "examples" / "watch_in_browser.py"), run_name="__main__")
    html = (tmp_path / "puma3_adaptive_residual.html").read_text()
    assert "<script" in html and 'src="http' not in html and "src='http" not in html  # nothing fetched
    assert "wrote" in capsys.readouterr().out


def test_own_loop_tracks_on_its_own_plant(capsys):
    """examples/own_loop.py: adaptive-residual through Tracker on a semi-implicit Euler plant at 2 ms (UR5 + 1 kg),
    within 0.01 deg over the waypoints and the hold."""
    runpy.run_path(str(ROOT / "examples" / "own_loop.py"), run_name="__main__")
    out = capsys.readouterr().out
    err = float(re.search(r"max \|error\| over the motion and the hold: ([0-9.]+) deg", out).group(1))
    assert err < 0.01, out
    assert "holding after the end: True" in out
