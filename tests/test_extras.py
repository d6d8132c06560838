"""Optional dependencies: a command whose extra is missing says which one to install, in one line, status 2."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from pinadapt.exceptions import MissingDependencyError
from pinadapt.extras import require

_BLOCKED = textwrap.dedent(
    """
    import importlib.abc, sys
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split(".")[0] in ("matplotlib", "meshcat", "trimesh"):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    sys.meta_path.insert(0, Block())
    from pinadapt.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


def test_require_imports_what_is_there():
    assert require("json", "a test").dumps([1]) == "[1]"


def test_require_names_the_extra_of_a_missing_module():
    with pytest.raises(MissingDependencyError, match=r"pip install 'pinadapt\[viz\]'") as info:
        require("trimesh_that_does_not_exist", "a test")
    assert isinstance(info.value, ImportError)


@pytest.mark.parametrize(
    ("argv", "module"),
    [
        (["plot", "run.npz"], "matplotlib"),
        (["view", "--html", "x.html"], "meshcat"),
        (["paper", "--out", "r"], "matplotlib"),
    ],
)
def test_a_command_without_its_extra_fails_in_one_line(tmp_path, argv, module):
    p = subprocess.run([sys.executable, "-c", _BLOCKED, *argv], cwd=tmp_path, capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and module in lines[0] and "pinadapt[viz]" in lines[0], p.stderr
    assert list(tmp_path.iterdir()) == []
