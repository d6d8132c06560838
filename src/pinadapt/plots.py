"""Figures from results (matplotlib, Agg only): the paper's Figs. 3-14 and the diagnostics of the adaptive runs.

Every function builds a :class:`matplotlib.figure.Figure` on an Agg canvas (no pyplot, no global backend state,
no display) and returns it; :func:`save_figure` writes it to PNG atomically. The figures:

- :func:`plot_errors`: tracking error per joint over time, one panel per run (the paper's Figs. 6-11);
- :func:`plot_torques`: applied torque per joint, one panel per joint, one line per run (Figs. 12-14);
- :func:`plot_linearization`: first-order term vs higher-order terms of the perturbation along the motion (Figs. 3-5);
- :func:`plot_identified`: identified vs analytic entries of A(k), B(k) over time, and trace(P(k));
- :func:`plot_trace_P`, :func:`plot_period_sweep`, :func:`plot_tuning`;
- :func:`plot_run`: the figures of one saved run (``pinadapt plot run.npz``).
"""

from __future__ import annotations

import io
import math
import struct
import threading
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .extras import require

require("matplotlib", "pinadapt's figures")
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg  # noqa: E402 - after the install hint
from matplotlib.figure import Figure  # noqa: E402

from .io import atomic_write_bytes  # noqa: E402
from .result import SimulationResult  # noqa: E402

#: Colours of joints 1, 2, 3, ... and of successive runs.
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")

#: PNG resolution [dots per inch].
DPI = 100


def new_figure(nrows: int = 1, ncols: int = 1, *, width: float = 7.0, height: float = 2.4, sharex: bool = True):
    """A figure on an Agg canvas and its (nrows, ncols) array of axes; ``height`` is per row [in]."""
    H = max(height * nrows, 3.0)  # [in]
    fig = Figure(figsize=(width, H))  # fixed margins: a layout engine costs more than drawing the figure
    _Canvas(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    fig.subplots_adjust(
        left=0.9 / width, right=1 - 0.2 / width, bottom=0.5 / H, top=1 - 0.45 / H, hspace=0.55, wspace=0.3
    )
    return fig, axes


def _title(ax, text: str) -> None:
    """A panel's title, at the top of the panel. Given explicitly, its height is not recomputed at every draw from the
    tight boxes of the row's tick labels (matplotlib's automatic placement, which lifts a title over tick labels
    drawn above the panel; these figures draw none there): that computation cost a third of the rendering."""
    ax.set_title(text, fontsize=9, y=1.0)


def _suptitle(fig: Figure, text: str) -> None:
    """A title over all panels, with room made for it at the top."""
    fig.suptitle(text, fontsize=10)
    fig.subplots_adjust(top=1 - 0.75 / fig.get_figheight())


#: zlib level of the PNG files: 1 instead of 6 (Pillow's default) encodes the paper's figures in about half the CPU
#: for 10% larger files (the same pixels).
PNG_COMPRESS_LEVEL = 1

_SHARED = threading.local()  # .renderers: (width, height, dpi) -> RendererAgg while figure_png draws, else unset


class _Canvas(FigureCanvasAgg):
    """An Agg canvas that, while :func:`figure_png` draws in this thread, draws on a renderer shared by every figure
    of its pixel size and resolution drawn so in this thread (else on its own, as matplotlib's).

    Matplotlib caches the layout of each text (its extent, and the parse of a math label such as a log axis's
    10^-3) per renderer: a figure drawn on a renderer of its own lays out again every tick label and title that
    the previous figures had laid out already. The renderer's pixels are cleared at the start of each draw, and the
    PNG is encoded before :func:`figure_png` returns, so the shared renderer changes no pixel (the paper's 22
    figures are the same pixels either way)."""

    def get_renderer(self):
        w, h = self.get_width_height(physical=True)
        key = (w, h, self.figure.dpi)
        shared = getattr(_SHARED, "renderers", None)
        if shared is None:
            own = self.__dict__.get("_own")
            if own is None or own[0] != key:
                own = self._own = (key, RendererAgg(w, h, self.figure.dpi))
            self.renderer = own[1]
        else:
            if key not in shared:
                if len(shared) >= 8:  # a few sizes recur; bounded (each holds a w x h x 4 buffer)
                    shared.pop(next(iter(shared)))
                shared[key] = RendererAgg(w, h, self.figure.dpi)
            self.renderer = shared[key]
        return self.renderer


def figure_png(fig: Figure, dpi: int = DPI) -> bytes:
    """The figure as PNG bytes (RGB when every pixel is opaque, else RGBA; 8 bits per channel).

    Matplotlib draws the pixels (``savefig`` to raw RGBA, with its handling of the resolution and the face colour)
    and :func:`png_bytes` encodes them: unfiltered rows, zlib level :data:`PNG_COMPRESS_LEVEL`, in 0.4 s of CPU for
    the paper's 22 figures against 0.9 s for Pillow's RGBA encoder at the same level (the same pixels, files of
    about the same size)."""
    buf = io.BytesIO()
    _SHARED.renderers = getattr(_SHARED, "cache", None) or {}
    try:
        fig.savefig(buf, format="rgba", dpi=dpi)
    finally:
        _SHARED.cache, _SHARED.renderers = _SHARED.renderers, None
    w = int(fig.get_figwidth() * dpi)
    rgba = np.frombuffer(buf.getbuffer(), dtype=np.uint8)
    if w <= 0 or rgba.size % (4 * w):
        raise RuntimeError(f"matplotlib drew {rgba.size} bytes, not rows of {w} RGBA pixels")
    return png_bytes(rgba.reshape(-1, w, 4), dpi)


def png_bytes(rgba: np.ndarray, dpi: float = DPI) -> bytes:
    """An (h, w, 4) uint8 RGBA image as PNG bytes: RGB when its alpha is 255 everywhere, else RGBA; its resolution
    recorded (pHYs, pixels per metre)."""
    h, w, _ = rgba.shape
    opaque = bool(rgba[..., 3].min() == 255) if rgba.size else True
    px = rgba[..., :3] if opaque else rgba
    rows = np.empty((h, 1 + w * px.shape[2]), dtype=np.uint8)
    rows[:, 0] = 0  # filter type 0 (none) on every row
    rows[:, 1:] = px.reshape(h, -1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ppm = round(dpi / 0.0254)
    return b"".join(
        (
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2 if opaque else 6, 0, 0, 0)),
            chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)),
            chunk(b"IDAT", zlib.compress(rows.tobytes(), PNG_COMPRESS_LEVEL)),
            chunk(b"IEND", b""),
        )
    )


def render_png(draw: Callable[[], Figure], dpi: int = DPI) -> bytes:
    """The figure ``draw()`` returns, as PNG bytes: how a worker process draws and renders a figure from a picklable
    ``functools.partial`` of a plot function (the same bytes as in this process: the same code draws them)."""
    return figure_png(draw(), dpi)


def save_figure(fig: Figure, path: str | Path, dpi: int = DPI) -> Path:
    """Write ``fig`` to ``path`` (PNG) atomically: a temporary file beside it, then a rename."""
    return atomic_write_bytes(Path(path), figure_png(fig, dpi))


def _label(result: SimulationResult) -> str:
    s = result.settings
    units = s.get("units")
    name = s.get("controller", "?") + (f" ({units})" if units and s.get("controller") != "pd" else "")
    return f"{name}, {s.get('payload', 0):g} kg, T = {result.period * 1e3:g} ms"


def _joint_names(result: SimulationResult) -> list[str]:
    return [f"joint {j + 1}" for j in range(result.error.shape[1])]


def _mark_divergence(ax, result: SimulationResult) -> None:
    if result.diverged:
        t = result.t[min(result.steps, len(result.t) - 1)]
        ax.axvline(t, color="k", ls=":", lw=1)
        ax.text(t, 0.95, " diverged", transform=ax.get_xaxis_transform(), va="top", fontsize=8)


def plot_errors(
    results: Sequence[SimulationResult], titles: Sequence[str] | None = None, *, unit: str = "deg", suptitle=None
) -> Figure:
    """Tracking error e_j(k) = q_j(k) - q_d,j(k) per joint over time, one panel per run (Figs. 6-11).

    Parameters
    ----------
    unit : ``deg`` or ``mm`` (joint error x the run's Table 1 radii).
    """
    results = list(results)
    fig, axes = new_figure(len(results), 1, height=2.2)
    for i, res in enumerate(results):
        ax = axes[i, 0]
        e = res.error  # (N+1, n) [rad]
        if unit == "mm":
            r = np.asarray(res.settings.get("table_radii") or np.ones(e.shape[1]), float)
            y, ylab = e * r * 1e3, "error [mm]"
        else:
            y, ylab = np.degrees(e), "error [deg]"
        for j, name in enumerate(_joint_names(res)):
            ax.plot(res.t, y[:, j], color=COLORS[j % len(COLORS)], lw=1.2, label=name)
        ax.axhline(0.0, color="0.6", lw=0.6)
        _mark_divergence(ax, res)
        ax.set_ylabel(ylab)
        _title(ax, titles[i] if titles else _label(res))
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=3, loc="best")
    axes[-1, 0].set_xlabel("time [s]")
    if suptitle:
        _suptitle(fig, suptitle)
    return fig


def plot_torques(
    results: Sequence[SimulationResult],
    labels: Sequence[str] | None = None,
    *,
    joints: Sequence[int] | None = None,
    limits: Sequence[float] | None = None,
    suptitle: str | None = None,
) -> Figure:
    """Applied torque tau_j(k) (after saturation) per joint, one panel per joint, one line per run (Figs. 12-14).

    Parameters
    ----------
    joints : 0-based joints to draw (default all).
    limits : (n,) effort limits [N m], drawn dashed.
    """
    results = list(results)
    n = results[0].tau.shape[1]
    joints = list(range(n)) if joints is None else list(joints)
    fig, axes = new_figure(len(joints), 1, height=2.2)
    for row, j in enumerate(joints):
        ax = axes[row, 0]
        for i, res in enumerate(results):
            lab = labels[i] if labels else _label(res)
            ax.step(res.t[:-1], res.tau[:, j], where="post", color=COLORS[i % len(COLORS)], lw=1.1, label=lab)
        if limits is not None:
            for s in (-1, 1):
                ax.axhline(s * limits[j], color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"tau_{j + 1} [N m]")
        _title(ax, f"applied torque, joint {j + 1}")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time [s]")
    if suptitle:
        _suptitle(fig, suptitle)
    return fig


def plot_torque_joint(
    groups: Sequence[tuple[str, Sequence[SimulationResult]]],
    joint: int,
    *,
    labels: Sequence[str] | None = None,
    limit: float | None = None,
    suptitle: str | None = None,
) -> Figure:
    """One joint's applied torque (the paper's Figs. 12-14): one panel per group (a controller), one line per run
    of the group (a load).

    Parameters
    ----------
    groups : (panel title, runs) pairs; joint : 0-based; labels : one per run of a group (default: its payload).
    limit : the joint's effort limit [N m], drawn dashed.
    """
    fig, axes = new_figure(len(groups), 1, height=2.0)
    for row, (title, runs) in enumerate(groups):
        ax = axes[row, 0]
        for i, res in enumerate(runs):
            lab = labels[i] if labels else f"{res.settings.get('payload', 0):g} kg"
            ax.step(res.t[:-1], res.tau[:, joint], where="post", color=COLORS[i % len(COLORS)], lw=1.1, label=lab)
            _mark_divergence(ax, res)
        if limit is not None:
            for s in (-1, 1):
                ax.axhline(s * limit, color="k", ls="--", lw=0.8)
        ax.set_ylabel("[N m]")
        _title(ax, title)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best", ncol=3)
    axes[-1, 0].set_xlabel("time [s]")
    _suptitle(fig, suptitle or f"applied torque, joint {joint + 1}")
    return fig


def plot_trace_P(results: Sequence[SimulationResult], labels: Sequence[str] | None = None) -> Figure:
    """trace(P(k)) of the RLS covariance (Eq. 15) over time, log scale, for the runs that record it."""
    fig, axes = new_figure(1, 1, height=3.0)
    ax = axes[0, 0]
    for i, res in enumerate(results):
        tr = res.diagnostics.get("trace_P")
        if tr is None:
            continue
        ax.semilogy(res.t[: len(tr)], tr, color=COLORS[i % len(COLORS)], label=labels[i] if labels else _label(res))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("trace P(k)")
    _title(ax, "RLS covariance (Eq. 15)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


#: Entries of A (row, column) and B shown by default for n = 3: the velocity rows (Eq. 5 at x_n, u_n).
def default_entries(n: int) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """A's entries (n+j, j) and (n+j, n+j), B's (n+j, j), j = 0..n-1: how each joint's acceleration depends on its
    own position, velocity and torque (0-based indices)."""
    A_e = [(n + j, j) for j in range(n)] + [(n + j, n + j) for j in range(n)]
    B_e = [(n + j, j) for j in range(n)]
    return A_e, B_e


def plot_identified(
    t: np.ndarray,
    A_hat: np.ndarray,
    B_hat: np.ndarray,
    A_ref: np.ndarray,
    B_ref: np.ndarray,
    *,
    trace_P: np.ndarray | None = None,
    entries: tuple[list[tuple[int, int]], list[tuple[int, int]]] | None = None,
    suptitle: str | None = None,
    ref_label: str = "analytic",
) -> Figure:
    """Identified (RLS, Eqs. 14-15) vs analytic (Eq. 5 discretized) entries of A(k) and B(k) over time.

    Parameters
    ----------
    t : (N,) [s]; A_hat, A_ref : (N, 2n, 2n); B_hat, B_ref : (N, 2n, n), in the same state units.
    trace_P : (N,), drawn in a last panel (log scale) when given.
    entries : (A entries, B entries) as 0-based (row, column) pairs (default :func:`default_entries`).
    """
    n = B_hat.shape[2]
    A_e, B_e = entries if entries is not None else default_entries(n)
    panels = [("A", i, j) for i, j in A_e] + [("B", i, j) for i, j in B_e]
    rows = math.ceil(len(panels) / 3) + (1 if trace_P is not None else 0)
    fig, axes = new_figure(rows, 3, width=10.0, height=2.0)
    for p, (name, i, j) in enumerate(panels):
        ax = axes[p // 3, p % 3]
        H, R = (A_hat, A_ref) if name == "A" else (B_hat, B_ref)
        ax.plot(t, H[:, i, j], color="tab:red", lw=1.1, label="identified")
        ax.plot(t, R[:, i, j], color="k", lw=1.0, ls="--", label=ref_label)
        _title(ax, f"{name}[{i + 1},{j + 1}]")
        ax.set_ylim(*_robust_limits(H[:, i, j], R[:, i, j]))
        ax.grid(alpha=0.3)
    for p in range(len(panels), (rows - (1 if trace_P is not None else 0)) * 3):
        axes[p // 3, p % 3].set_visible(False)
    axes[0, 0].legend(fontsize=7)
    if trace_P is not None:
        last = axes[-1]
        for ax in last[1:]:
            ax.set_visible(False)
        last[0].semilogy(t[: len(trace_P)], trace_P, color="tab:purple")
        _title(last[0], "trace P(k)")
        last[0].grid(alpha=0.3, which="both")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if suptitle:
        _suptitle(fig, suptitle)
    return fig


def _robust_limits(*series: np.ndarray, q: float = 2.0) -> tuple[float, float]:
    """y limits from the q-th to the (100-q)-th percentile of the finite values (a start-up transient or a spike
    would otherwise flatten everything else), padded by 10%; the analytic curve always stays in view."""
    x = np.concatenate([np.asarray(s, float).ravel() for s in series])
    x = x[np.isfinite(x)]
    if x.size == 0:
        return -1.0, 1.0
    lo, hi = np.percentile(x, [q, 100 - q])
    ref = np.asarray(series[-1], float)
    ref = ref[np.isfinite(ref)]
    if ref.size:
        lo, hi = min(lo, ref.min()), max(hi, ref.max())
    pad = 0.1 * (hi - lo) if hi > lo else max(abs(hi), 1e-12) * 0.1
    return float(lo - pad), float(hi + pad)


def plot_linearization(
    t: np.ndarray,
    first_order: np.ndarray,
    higher_order: np.ndarray,
    *,
    joints: Sequence[int] | None = None,
    suptitle: str | None = None,
    ylabel: str = "acceleration [rad/s^2]",
) -> Figure:
    """The paper's Figs. 3-5: along the motion, the first-order term (A dx + B du) of the perturbed dynamics and the
    higher-order terms (the rest of f(x_n + dx, u_n + du) - f(x_n, u_n)), one panel per joint.

    Parameters
    ----------
    t : (N,) [s]; first_order, higher_order : (N, n) per joint (the velocity rows of Eq. 5).
    """
    n = first_order.shape[1]
    joints = list(range(n)) if joints is None else list(joints)
    fig, axes = new_figure(len(joints), 1, height=2.3)
    for row, j in enumerate(joints):
        ax = axes[row, 0]
        ax.plot(t, first_order[:, j], color="tab:blue", lw=1.2, label="first-order term")
        ax.plot(t, higher_order[:, j], color="tab:red", lw=1.2, label="higher-order terms")
        ax.set_ylabel(ylabel)
        _title(ax, f"joint {j + 1}")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    if suptitle:
        _suptitle(fig, suptitle)
    return fig


def plot_period_sweep(summary: Sequence[dict], *, suptitle: str | None = None) -> Figure:
    """Worst-case error vs sampling period T, per controller: the band over the 8 sign patterns (min to max)."""
    fig, axes = new_figure(1, 1, height=3.4, width=6.5)
    ax = axes[0, 0]
    variants = list(dict.fromkeys(s["variant"] for s in summary))
    for i, v in enumerate(variants):
        ss = sorted((s for s in summary if s["variant"] == v), key=lambda s: s["period_s"])
        T = np.array([s["period_s"] for s in ss]) * 1e3
        lo = np.array([s["worst_case_mm_min"] for s in ss], float)
        hi = np.array([s["worst_case_mm_max"] for s in ss], float)
        hi_plot = np.where(np.isfinite(hi), hi, np.nan)
        c = COLORS[i % len(COLORS)]
        ax.fill_between(T, lo, hi_plot, color=c, alpha=0.25)
        ax.plot(T, lo, color=c, marker="o", lw=1.0, label=v)
        ax.plot(T, hi_plot, color=c, marker="^", lw=1.0)
        for Ti, h in zip(T, hi, strict=True):
            if not np.isfinite(h):
                ax.annotate("div.", (Ti, lo[list(T).index(Ti)]), fontsize=7, color=c)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("sampling period T [ms]")
    ax.set_ylabel("worst-case error [mm]")
    _title(ax, "band: best to worst of the 8 inertia sign patterns (max load)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    if suptitle:
        _suptitle(fig, suptitle)
    return fig


def plot_tuning(summary: Sequence[dict], paper_values: dict[str, float]) -> Figure:
    """Worst-case error vs Q, R and P(0) by decades (one panel each), one line per variant; the paper's value is
    marked by a vertical line."""
    params = ("Q", "R", "P0")
    fig, axes = new_figure(1, 3, width=10.0, height=3.2, sharex=False)
    for p, name in enumerate(params):
        ax = axes[0, p]
        ss = [s for s in summary if s.get("parameter") == name]
        for i, s in enumerate(ss):
            y = np.array([np.nan if d else e for e, d in zip(s["worst_case_mm"], s["diverged"], strict=True)], float)
            ax.loglog(s["values"], y, marker="o", color=COLORS[i % len(COLORS)], label=s["variant"])
        ax.axvline(paper_values[name], color="k", ls=":", lw=1)
        ax.set_xlabel(f"{name} (scalar x I)")
        _title(ax, f"sweep of {name}")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("worst-case error [mm]")
    axes[0, 0].legend(fontsize=8)
    return fig


def plot_run(
    result: SimulationResult,
    out_dir: str | Path,
    *,
    prefix: str = "run",
    comparison: dict | None = None,
    limits: Sequence[float] | None = None,
) -> list[Path]:
    """The figures of one run, written to ``out_dir``: errors, torques and, for runs that record them, trace(P)
    and identified vs analytic A/B.

    Parameters
    ----------
    comparison : a dict with ``t`` (M,), ``A_hat``, ``B_hat``, ``A_ref``, ``B_ref`` (M, 2n, .) and optionally ``k``
        (M,), the steps compared (:func:`pinadapt.experiments.identified.comparison`).
    limits : (n,) effort limits [N m], drawn on the torque panels.

    Returns
    -------
    list of Path : the PNG files written: ``{prefix}_errors.png``, ``{prefix}_torques.png`` and, when there is
    something to draw, ``{prefix}_trace_P.png``, ``{prefix}_identified.png``.
    """
    out = Path(out_dir)
    paths = [
        save_figure(plot_errors([result]), out / f"{prefix}_errors.png"),
        save_figure(plot_torques([result], limits=limits), out / f"{prefix}_torques.png"),
    ]
    if "trace_P" in result.diagnostics:
        paths.append(save_figure(plot_trace_P([result]), out / f"{prefix}_trace_P.png"))
    if comparison is not None:
        tr = result.diagnostics.get("trace_P")
        if tr is not None and "k" in comparison:
            tr = np.asarray(tr)[np.asarray(comparison["k"], dtype=int)]
        fig = plot_identified(
            comparison["t"],
            comparison["A_hat"],
            comparison["B_hat"],
            comparison["A_ref"],
            comparison["B_ref"],
            trace_P=tr,
            suptitle=f"identified vs analytic A(k), B(k): {_label(result)}",
        )
        paths.append(save_figure(fig, out / f"{prefix}_identified.png"))
    return paths
