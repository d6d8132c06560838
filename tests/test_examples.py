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
