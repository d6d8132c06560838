"""pinadapt.io: only regular files are replaced, write errors are one line, a folder of results is swapped in whole.

A full disk is made two ways: a real 64 KiB tmpfs (where the process may mount one: root on Linux) and, on every
machine, ``os.fsync`` replaced by one that fails with ENOSPC, as a full disk does at the flush.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pinadapt import io as pio
from pinadapt.cli import main
from pinadapt.exceptions import InvalidParameterError, OutputError


def _enospc(fd):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _one_line(capsys) -> str:
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def test_only_regular_files_are_replaced(tmp_path):
    target = tmp_path / "target.json"
    target.write_text("old\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    for path, kind in ((link, "symbolic link"), ("/dev/null", "character device"), (tmp_path, "folder")):
        with pytest.raises(InvalidParameterError, match=kind):
            pio.check_writable(path, "--json")
        with pytest.raises((InvalidParameterError, OutputError)):
            pio.atomic_write_text(path, "new\n")
    assert link.is_symlink() and target.read_text() == "old\n" and os.path.exists("/dev/null")
    assert pio.check_writable(target) == target  # a regular file is replaced
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(InvalidParameterError, match="named pipe"):
        pio.check_writable(tmp_path / "fifo")


def test_dash_writes_to_stdout(capfd):
    assert pio.atomic_write_text("-", "hello\n") == Path("-")
    assert capfd.readouterr().out == "hello\n"


def test_simulate_json_to_stdout_puts_the_table_on_stderr(capfd):
    import json

    assert main(["simulate", "--duration", "0.01", "--json", "-"]) == 0
    out, err = capfd.readouterr()
    assert json.loads(out)["settings"]["controller"] == "pd"  # stdout is the JSON alone
    assert "max |e| mm" in err and "puma3 / pd" in err


@pytest.mark.parametrize("cmd", ["simulate-json", "simulate-save"])
def test_a_full_disk_is_one_line_and_leaves_nothing(cmd, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pio.os, "fsync", _enospc)
    opt = "--json" if cmd == "simulate-json" else "--save"
    target = tmp_path / "new" / ("m.json" if opt == "--json" else "r.npz")
    assert main(["simulate", "--duration", "0.01", opt, str(target)]) == 2
    line = _one_line(capsys)
    assert line.startswith("pinadapt simulate: error: cannot write") and "No space left on device (ENOSPC)" in line
    assert list(tmp_path.iterdir()) == []  # no file, no temporary file, no folder made for it


def test_faults_on_a_full_disk_leaves_no_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pio.os, "fsync", _enospc)
    out = tmp_path / "results" / "faults"
    argv = ["faults", "--out", str(out), "--no-long", "--scenarios", "carried", "--variants", "pd", "--quiet"]
    assert main(argv) == 2
    assert "No space left on device (ENOSPC)" in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_staged_folder_keeps_the_previous_run_on_failure(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("old run\n")
    (out / "mine.txt").write_text("not a result\n")
    with pytest.raises(RuntimeError), pio.staged_folder(out, ["report.md", "table.csv"]) as stage:
        (stage / "report.md").write_text("half of a new run\n")
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "report.md"]
    assert (out / "report.md").read_text() == "old run\n"
    (out / "table.csv").write_text("stale\n")
    with pio.staged_folder(out, ["report.md", "table.csv"]) as stage:
        (stage / "report.md").write_text("new run\n")
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "report.md"]  # the stale table is gone
    assert (out / "report.md").read_text() == "new run\n"
    new = tmp_path / "a" / "b"
    with pytest.raises(KeyboardInterrupt), pio.staged_folder(new) as stage:
        raise KeyboardInterrupt
    assert not (tmp_path / "a").exists()


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A real 64 KiB tmpfs, where this process may mount one (else the test is skipped)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if not sys.platform.startswith("linux") or shutil.which("mount") is None:
        pytest.skip("no mount(8)")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip("cannot mount a tmpfs here: " + proc.stderr.decode(errors="replace").strip())
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_a_real_full_disk(tiny_tmpfs):
    (tiny_tmpfs / "filler").write_bytes(b"x" * 60_000)
    env = {**os.environ}
    proc = subprocess.run(
        [sys.executable, "-m", "pinadapt", "simulate", "--duration", "0.2", "--save", str(tiny_tmpfs / "r.npz")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    # refused before the run: the result's estimated size (201 samples, > 64 KiB) is above the free space
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("pinadapt simulate: error: --save") and "no space left on the device" in line, line
    assert sorted(p.name for p in tiny_tmpfs.iterdir()) == ["filler"]


def test_dev_full_through_the_api():
    with pytest.raises(InvalidParameterError, match="character device"):
        pio.atomic_write_bytes("/dev/full", b"x")


def test_sigterm_during_paper_keeps_the_previous_complete_run(tmp_path):
    """A real ``pinadapt paper`` process, SIGTERM once its first figure exists: the folder still holds exactly the
    previous (complete) run, no figure of the new one, no staging folder."""
    import signal
    import time

    from pinadapt.experiments.reproduce import OUTPUTS

    out = tmp_path / "results"
    (out / "figures").mkdir(parents=True)
    for name in OUTPUTS:
        if name != "figures":
            (out / name).write_text(f"previous {name}\n")
    (out / "figures" / "old.png").write_bytes(b"previous figure")
    (out / "faults").mkdir()  # another command's folder beside the run: left alone
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    env = {**os.environ, "MPLBACKEND": "Agg"}
    argv = [sys.executable, "-m", "pinadapt", "paper", "--quick", "--controllers", "pd", "--out", str(out)]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 400
        while time.monotonic() < deadline and proc.poll() is None:
            if list(out.glob(".pinadapt-staging-*/figures/*.png")):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before its first figure"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "pinadapt paper: interrupted"
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    assert (out / "report.md").read_text() == "previous report.md\n"


def test_a_killed_runs_staging_folder_is_removed_by_the_next_run(tmp_path):
    """SIGKILL cannot be caught: the staging folder of a killed run stays behind. The next run into the same folder
    removes it (its name carries the pid of a process that no longer runs), and leaves a live process's alone."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    (out / f".pinadapt-staging-{dead.pid}-abc" / "figures").mkdir(parents=True)
    (out / f".pinadapt-old-{dead.pid}-def").mkdir()
    alive = out / f".pinadapt-staging-{os.getpid()}-ghi"
    alive.mkdir()
    (out / ".pinadapt-staging-notapid").mkdir()  # not a name pinadapt makes: left alone
    with pio.staged_folder(out, ["a.txt"]) as stage:
        (stage / "a.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == sorted(["a.txt", alive.name, ".pinadapt-staging-notapid"])
