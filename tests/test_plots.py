"""Tests of ``pinadapt.plots``: every figure function on hand-made and short real runs, valid PNG files written
atomically, and what the panels hold (lines, limits) where that is the point of the figure."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from pinadapt import plots
from pinadapt import run as run_sim
from pinadapt.experiments.runner import limit_blas_threads

limit_blas_threads(1)  # threaded BLAS on 9x9 matrices only contends (the adaptive run's A, B comparison)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_MAGIC
    with Image.open(io.BytesIO(data)) as im:
        im.verify()
    with Image.open(io.BytesIO(data)) as im:
        return im.size


@pytest.fixture(scope="module")
def short_runs():
    """A PD and a paper-adaptive run over a 0.2 s motion (200 steps), with 2.3 kg."""
    kw = dict(payload=2.3, motion_duration=0.2, q0_deg=(0.0, 45.0, 45.0), qf_deg=(10.0, 35.0, 55.0))
    return run_sim(controller="pd", **kw), run_sim(controller="adaptive", options={"units": "deg"}, **kw)


def test_plot_errors_panels_and_lines(make_result):
    e = np.column_stack([np.linspace(0, 1, 11), np.linspace(0, -2, 11), np.zeros(11)])
    res = make_result(e, np.zeros((10, 3)), settings={"controller": "pd", "payload": 0.0})
    fig = plots.plot_errors([res, res], ["a", "b"])
    assert isinstance(fig, Figure)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 2 and axes[0].get_title() == "a"
    lines = axes[0].get_lines()
    np.testing.assert_allclose(lines[1].get_ydata(), e[:, 1])  # joint 2 in degrees, as given
    assert _png_size(plots.figure_png(fig))[0] > 100


def test_plot_errors_in_mm_uses_the_table_radii(make_result):
    e = np.ones((3, 3))
    res = make_result(e, np.zeros((2, 3)), settings={"table_radii": [1.0, 1.0, 0.5]})
    ax = plots.plot_errors([res], unit="mm").axes[0]
    np.testing.assert_allclose(
        [ln.get_ydata()[0] for ln in ax.get_lines()[:3]], np.radians(1.0) * 1e3 * np.array([1, 1, 0.5])
    )


def test_plot_torques_draws_the_limits(short_runs):
    fig = plots.plot_torques(list(short_runs), ["pd", "adaptive"], limits=[97.6, 186.4, 89.4])
    ax = fig.axes[1]
    hlines = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert sorted(ln.get_ydata()[0] for ln in hlines) == [-186.4, 186.4]


def test_plot_torque_joint_one_panel_per_group(short_runs):
    fig = plots.plot_torque_joint([("PD", [short_runs[0]]), ("adaptive", [short_runs[1]])], 1, limit=186.4)
    assert [ax.get_title() for ax in fig.axes] == ["PD", "adaptive"]
    np.testing.assert_array_equal(fig.axes[0].get_lines()[0].get_ydata()[:-1], short_runs[0].tau[:-1, 1])


def test_plot_identified_and_trace(short_runs):
    res = short_runs[1]
    A, B = res.diagnostics["A_hat"], res.diagnostics["B_hat"]
    t = res.t[:-1]
    fig = plots.plot_identified(t, A, B, A * 0 + np.eye(6), B * 0, trace_P=res.diagnostics["trace_P"])
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert "A[4,1]" in titles and "B[6,3]" in titles and "trace P(k)" in titles
    fig2 = plots.plot_trace_P([short_runs[0], res])  # the PD run has no trace_P: skipped
    assert len(fig2.axes[0].get_lines()) == 1


def test_robust_limits_ignore_a_start_up_spike_but_keep_the_reference():
    x = np.r_[100.0, np.zeros(999)]
    ref = np.full(1000, 0.5)
    lo, hi = plots._robust_limits(x, ref)
    assert hi < 1.0 and lo <= 0.0 <= 0.5 <= hi


def test_plot_linearization_and_sweeps():
    t = np.linspace(0, 1, 50)
    first = np.column_stack([np.sin(t), np.cos(t), t])
    fig = plots.plot_linearization(t, first, 0.01 * first, joints=[2])
    assert len(fig.axes) == 1 and fig.axes[0].get_title() == "joint 3"
    summary = [
        {"variant": "pd", "period_s": T, "worst_case_mm_min": 1.0 * T, "worst_case_mm_max": 2.0 * T}
        for T in (1e-3, 1e-2)
    ]
    plots.figure_png(plots.plot_period_sweep(summary))
    tuning = [
        {"variant": "adaptive-si", "parameter": p, "values": [1, 10], "worst_case_mm": [1.0, 2.0],
         "diverged": [False, True]}
        for p in ("Q", "R", "P0")
    ]  # fmt: skip
    fig = plots.plot_tuning(tuning, {"Q": 1, "R": 1, "P0": 1})
    assert len(fig.axes) == 3


def test_save_figure_is_a_valid_png_and_leaves_no_temporary(tmp_path, make_result):
    res = make_result(np.zeros((3, 3)), np.zeros((2, 3)))
    path = plots.save_figure(plots.plot_errors([res]), tmp_path / "sub" / "e.png")
    assert path.exists() and _png_size(path.read_bytes())[1] > 100
    assert [p.name for p in path.parent.iterdir()] == ["e.png"]


def _pixels(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGBA"))


def test_figure_png_has_matplotlibs_pixels_on_a_shared_renderer(make_result, short_runs):
    """Figures of one size drawn one after the other on the renderer they share, and a log axis's math labels laid
    out once for both: every pixel as matplotlib's own PNG of each figure (exact)."""
    e = np.column_stack([np.linspace(0, 1, 11), np.linspace(0, -2, 11), np.zeros(11)])
    res = make_result(e, np.zeros((10, 3)), settings={"controller": "pd", "payload": 0.0})
    figs = [plots.plot_errors([res], ["a"]), plots.plot_trace_P([short_runs[1]]), plots.plot_errors([res], ["b"])]
    ours = [plots.figure_png(f) for f in figs]
    for f, png in zip(figs, ours, strict=True):
        buf = io.BytesIO()
        f.savefig(buf, format="png", dpi=plots.DPI)
        np.testing.assert_array_equal(_pixels(png), _pixels(buf.getvalue()))
    assert not np.array_equal(_pixels(ours[0]), _pixels(ours[2]))  # the second figure is not the first's pixels


def test_png_bytes_round_trip_opaque_and_transparent():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(7, 5, 4), dtype=np.uint8)
    opaque = img.copy()
    opaque[..., 3] = 255
    for a, mode in ((opaque, "RGB"), (img, "RGBA")):
        data = plots.png_bytes(a, dpi=100)
        with Image.open(io.BytesIO(data)) as im:
            assert im.mode == mode and im.size == (5, 7)
            assert round(im.info["dpi"][0]) == 100
        np.testing.assert_array_equal(_pixels(data), a)


def test_plot_run_writes_the_adaptive_figures(tmp_path, short_runs):
    res = short_runs[1]
    A, B = res.diagnostics["A_hat"], res.diagnostics["B_hat"]
    cmp = {"t": res.t[:-1], "A_hat": A, "B_hat": B, "A_ref": A, "B_ref": B, "k": np.arange(len(res.t) - 1)}
    paths = plots.plot_run(res, tmp_path, prefix="x", comparison=cmp, limits=[97.6, 186.4, 89.4])
    assert [p.name for p in paths] == ["x_errors.png", "x_torques.png", "x_trace_P.png", "x_identified.png"]
    for p in paths:
        _png_size(p.read_bytes())
    assert [p.name for p in plots.plot_run(short_runs[0], tmp_path, prefix="pd")] == ["pd_errors.png", "pd_torques.png"]
