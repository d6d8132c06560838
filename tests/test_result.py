"""SimulationResult: the .npz round trip, atomic writing, and refusing files that are not runs."""

from __future__ import annotations

import numpy as np
import pytest

from pinadapt import PinadaptError, SimulationResult

ERROR_DEG = [[0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [-3.0, 1.0, 1.0]]
TAU = [[1.0, -5.0, 0.0], [2.0, 3.0, -7.0]]


@pytest.fixture
def res(make_result):
    rng = np.random.default_rng(5)
    e = np.array(ERROR_DEG)
    e[2] = np.nan  # a diverged run's tail
    return make_result(
        e,
        TAU,
        [[True, False, False], [False, False, True]],
        period=0.01,
        settings={"controller": "pd", "robot": "puma3", "payload": 2.3, "payload_frame": None, "Kp": [100.0] * 3},
        diagnostics={"trace_P": rng.normal(size=2), "A_hat": rng.normal(size=(2, 6, 6))},
        diverged=True,
        reason="step 2 (t = 0.0200 s): a reason",
        steps=2,
        wall_time_s=0.125,
    )


def assert_same(a: SimulationResult, b: SimulationResult) -> None:
    for k in SimulationResult._ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype, k
        np.testing.assert_array_equal(x, y, err_msg=k)  # NaN == NaN here
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k])
    assert (a.settings, a.diverged, a.reason, a.steps, a.wall_time_s) == (
        b.settings,
        b.diverged,
        b.reason,
        b.steps,
        b.wall_time_s,
    )


def test_round_trip(res, tmp_path):
    path = res.save(tmp_path / "run.npz")
    back = SimulationResult.load(path)
    assert_same(res, back)
    assert back.saturated.dtype == bool
    assert isinstance(back.diverged, bool) and isinstance(back.steps, int)
    assert back.period == pytest.approx(0.01) and back.controller == "pd" and back.robot == "puma3"


def test_settings_with_numpy_values_are_saved(res, tmp_path):
    res.settings["inertia_scale"] = np.array([1.1, 0.9, 1.1])
    res.settings["seed"] = np.int64(3)
    back = SimulationResult.load(res.save(tmp_path / "run.npz"))
    assert back.settings["inertia_scale"] == [1.1, 0.9, 1.1] and back.settings["seed"] == 3


def test_save_is_atomic_and_creates_folders(res, tmp_path):
    path = tmp_path / "sub" / "dir" / "run.npz"
    res.save(path)
    res.save(path)  # overwriting works
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.npz"]  # no temporary file left behind
    with pytest.raises(PinadaptError):
        res.save(tmp_path)  # a folder, not a file name


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "plain-npz"])
def test_load_refuses_what_is_not_a_run(res, tmp_path, kind):
    path = tmp_path / "bad.npz"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("hello\n")
    elif kind == "truncated":
        good = res.save(tmp_path / "good.npz").read_bytes()
        path.write_bytes(good[: len(good) // 2])
    elif kind == "plain-npz":
        np.savez(path, t=np.zeros(3))
    with pytest.raises(PinadaptError, match="not a pinadapt run"):
        SimulationResult.load(path)


def test_a_real_zip_bomb_is_refused_before_it_is_decompressed(res, tmp_path, monkeypatch):
    """8 MiB of zeros deflate to about 8 KiB; with a 1 MiB budget the member's declared size refuses it."""
    import zipfile

    path = res.save(tmp_path / "run.npz")
    with zipfile.ZipFile(path, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("diag__bomb.npy", b"\0" * (8 * 2**20))
    assert path.stat().st_size < 2**20
    monkeypatch.setenv("PINADAPT_MAX_MEMORY", "1M")
    with pytest.raises(PinadaptError, match=r"declare 8(\.\d+)? MiB uncompressed .* budget of 1 MiB"):
        SimulationResult.load(path)
