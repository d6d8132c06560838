"""Trajectories of one's own: joint positions at given times (waypoints), or sampled motions (``t, q[, v, a]``).

Waypoints are interpolated by a **monotone C2 quintic Hermite spline** (:class:`Waypoints`): on each interval
[t_i, t_(i+1)] one quintic matches the positions, velocities and accelerations at both ends, so position,
velocity and acceleration are continuous (C2, as the controllers' nominal torques RNEA(q, qd, qdd) need).
The knot accelerations are 0 and, unless given, the knot velocities are the Fritsch-Carlson (monotone cubic, as in
PCHIP) slopes limited to twice the smaller adjacent secant slope, 0 where the motion changes direction and at
both ends (the arm starts and stops at rest). With these the quintic never overshoots: each joint stays between
the two waypoints of every interval (it is monotone there; checked in ``tests/test_waypoints.py`` on a grid of
knot slopes). Velocities given by the user are used as given (and may overshoot).

Samples (:class:`Samples`) are a motion already sampled, e.g. logged from a robot: times, positions and
optionally velocities and accelerations. Missing derivatives are those of the not-a-knot cubic spline through the
highest given quantity (scipy's ``CubicSpline``), so v and a are consistent with q. On the run's period the samples
are used as they are; on another grid they are refused unless ``resample=True`` (then every given quantity is
interpolated by its cubic spline at the run's period): a 5 ms log on a 1 ms plant is never run silently.

Units: SI in Python (rad for revolute joints, m for prismatic ones, s); in CSV files, degrees for revolute and
continuous joints and metres for prismatic ones (see :mod:`pinadapt.units`).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from . import units
from .blas import scipy_linalg
from .exceptions import InvalidParameterError
from .trajectory import GRID_TOLERANCE, Reference, Trajectory, _array

#: The interpolation of :class:`Waypoints`, as recorded in a run's settings.
WAYPOINT_METHOD = "monotone C2 quintic Hermite (Fritsch-Carlson knot velocities <= 2 secants, zero knot accelerations)"

#: Knot velocities are limited to this multiple of the smaller adjacent secant slope: below it a quintic Hermite
#: segment with zero end accelerations is monotone (the largest such factor is about 2.1).
SLOPE_LIMIT = 2.0

#: Largest file read as a trajectory [bytes]: 1e5 samples of 13 columns of text is about 15 MB.
MAX_FILE_BYTES = 50_000_000


def _times(name: str, t) -> np.ndarray:
    t = _array(name, t, 1)
    if len(t) < 2:
        raise InvalidParameterError(name, t.tolist(), f"needs at least 2 times, got {len(t)}")
    d = np.diff(t)
    if not np.all(d > 0):
        k = int(np.argmin(d > 0))
        raise InvalidParameterError(
            name, f"t[{k}] = {t[k]:g}, t[{k + 1}] = {t[k + 1]:g}", "times must strictly increase"
        )
    return t


def array_hash(*arrays) -> str:
    """sha256 of the arrays' float64 bytes (None entries skipped): what identifies a trajectory given as arrays."""
    h = hashlib.sha256()
    for a in arrays:
        if a is not None:
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def monotone_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot velocities (K, n): Fritsch-Carlson weighted harmonic mean of the secants, limited, 0 at ends/extrema."""
    h = np.diff(t)[:, None]  # (K-1, 1)
    delta = np.diff(y, axis=0) / h  # secant slopes (K-1, n)
    d = np.zeros_like(y)
    if len(t) > 2:
        d0, d1 = delta[:-1], delta[1:]
        h0, h1 = h[:-1], h[1:]
        w0, w1 = 2 * h1 + h0, h1 + 2 * h0
        same = d0 * d1 > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            hm = (w0 + w1) / (w0 / d0 + w1 / d1)
        inner = np.where(same, hm, 0.0)
        lim = SLOPE_LIMIT * np.minimum(np.abs(d0), np.abs(d1))
        d[1:-1] = np.clip(inner, -lim, lim)
    return d


class Waypoints(Trajectory):
    """Joint positions at times, interpolated by the monotone C2 quintic Hermite spline (:mod:`pinadapt.waypoints`).

    Before t = 0 the motion rests at q[0]; after the last time it rests at q[-1] (velocity and acceleration 0
    when the last velocity is 0, as by default).

    Parameters
    ----------
    t : (K,) array_like
        Times [s], strictly increasing, K >= 2; the motion is shifted to start at 0 (t - t[0]).
    q : (K, nv) array_like
        Joint positions [rad, m for prismatic joints] (tangent-space angles for arms with nq != nv).
    v : (K, nv) array_like, optional
        Joint velocities at the waypoints [rad/s, m/s] (default: monotone slopes, rest at the ends).
    source : str
        What the waypoints came from, recorded in the run's settings (a file name, default ``"array"``).
    """

    name = "waypoints"

    def __init__(self, t, q, v=None, *, source: str = "array"):
        t = _times("waypoints t", t)
        q = _array("waypoints q", q, 2, rows=len(t))
        vel = monotone_slopes(t, q) if v is None else _array("waypoints v", v, 2, rows=len(t), cols=q.shape[1])
        super().__init__(q[0], q[-1], float(t[-1] - t[0]))
        self.t_knots, self.q_knots, self.v_knots = t - t[0], q, vel
        self.velocities_given = v is not None
        self.source = str(source)
        self.sha256 = array_hash(t, q, None if v is None else vel)

    def profile(self, tau):  # pragma: no cover - sample() is overridden
        raise NotImplementedError

    def sample(self, t):
        """q, qd, qdd at times t [s] ((len(t), nv) each, or (nv,) for a scalar t)."""
        ta = np.atleast_1d(np.asarray(t, dtype=float))
        tk, y, d = self.t_knots, self.q_knots, self.v_knots
        tc = np.clip(ta, 0.0, tk[-1])
        i = np.clip(np.searchsorted(tk, tc, side="right") - 1, 0, len(tk) - 2)
        h = (tk[i + 1] - tk[i])[:, None]
        s = ((tc - tk[i])[:, None]) / h
        p0, p1, m0, m1 = y[i], y[i + 1], d[i] * h, d[i + 1] * h
        s2, s3 = s * s, s * s * s
        s4, s5 = s3 * s, s3 * s2
        # Quintic Hermite basis with zero end accelerations (positions p0, p1; scaled velocities m0, m1).
        H1 = 10 * s3 - 15 * s4 + 6 * s5
        H2 = s - 6 * s3 + 8 * s4 - 3 * s5
        H3 = -4 * s3 + 7 * s4 - 3 * s5
        dH1 = 30 * s2 - 60 * s3 + 30 * s4
        dH2 = 1 - 18 * s2 + 32 * s3 - 15 * s4
        dH3 = -12 * s2 + 28 * s3 - 15 * s4
        ddH1 = 60 * s - 180 * s2 + 120 * s3
        ddH2 = -36 * s + 96 * s2 - 60 * s3
        ddH3 = -24 * s + 84 * s2 - 60 * s3
        dp = p1 - p0
        q = p0 + H1 * dp + H2 * m0 + H3 * m1
        qd = (dH1 * dp + dH2 * m0 + dH3 * m1) / h
        qdd = (ddH1 * dp + ddH2 * m0 + ddH3 * m1) / (h * h)
        before, after = (ta < 0.0)[:, None], (ta > tk[-1])[:, None]
        qd = np.where(before, 0.0, np.where(after, 0.0, qd))
        qdd = np.where(before | after, 0.0, qdd)
        if np.ndim(t) == 0:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def record(self) -> dict:
        """What a run's settings keep of it: kind, method, source (file or ``"array"``) and sha256."""
        return {
            "kind": "waypoints",
            "method": WAYPOINT_METHOD if not self.velocities_given else "C2 quintic Hermite (given knot velocities)",
            "source": self.source,
            "sha256": self.sha256,
            "times_s": self.t_knots.tolist(),
        }

    def __repr__(self) -> str:
        return f"Waypoints({len(self.t_knots)} points over {self.duration:g} s, source={self.source!r})"


class Samples:
    """A sampled motion: times, positions and optionally velocities and accelerations (:mod:`pinadapt.waypoints`).

    Parameters
    ----------
    t : (K,) array_like
        Times [s], strictly increasing (shifted to start at 0).
    q : (K, nv) array_like
        Positions [rad, m] (tangent-space angles for arms with nq != nv).
    v : (K, nv) array_like, optional
        Velocities [rad/s, m/s] (default: the derivative of the cubic spline through q).
    a : (K, nv) array_like, optional
        Accelerations [rad/s^2, m/s^2] (default: that of the cubic spline through v, or through q without v).
    resample : bool
        Interpolate to the run's period when the samples are on another grid (default False: refused).
    source : str
        Recorded in the run's settings (a file name, default ``"array"``).
    """

    name = "samples"

    def __init__(self, t, q, v=None, a=None, *, resample: bool = False, source: str = "array"):
        t = _times("samples t", t)
        self.q = _array("samples q", q, 2, rows=len(t))
        n = self.q.shape[1]
        self.v = None if v is None else _array("samples v", v, 2, rows=len(t), cols=n)
        self.a = None if a is None else _array("samples a", a, 2, rows=len(t), cols=n)
        self.t = t - t[0]
        self.duration = float(self.t[-1])
        self.resample = bool(resample)
        self.source = str(source)
        self.sha256 = array_hash(t, self.q, self.v, self.a)

    def _derivatives(self) -> tuple[np.ndarray, np.ndarray]:
        """v, a at the samples: as given, else the derivatives of the cubic spline of the highest given one."""
        t = self.t
        if self.v is None:
            sp = _cubic_spline(t, self.q)
            v = sp(t, 1)
            a = sp(t, 2) if self.a is None else self.a
        else:
            v = self.v
            a = _cubic_spline(t, v)(t, 1) if self.a is None else self.a
        return v, a

    def on_grid(self, period: float) -> bool:
        """Whether the samples are every ``period`` seconds (to :data:`GRID_TOLERANCE` of it)."""
        return bool(np.abs(np.diff(self.t) - period).max() <= GRID_TOLERANCE * period)

    def angles(self, period: float, duration: float | None = None) -> tuple[np.ndarray, ...]:
        """t, theta, v, a (N+1 rows) every ``period`` [s] over ``duration`` (default: the samples' span).

        Past the last sample the motion rests at its last position (v = a = 0).

        Raises
        ------
        InvalidParameterError
            When the samples are not on the period's grid and ``resample`` is False (both periods named).
        """
        T = float(period)
        D = self.duration if duration is None else float(duration)
        N = int(math.ceil(D / T - 1e-9))
        if N < 1:
            raise InvalidParameterError("period", period, f"longer than the run ({D:g} s)")
        tk = np.arange(N + 1) * T
        v, a = self._derivatives()
        if self.on_grid(T):
            K = len(self.t)
            m = min(K, N + 1)
            theta, vv, aa = (np.repeat(x[-1:], N + 1, axis=0) for x in (self.q, v, a))
            theta[:m], vv[:m], aa[:m] = self.q[:m], v[:m], a[:m]
            vv[m:], aa[m:] = 0.0, 0.0
            return tk, theta, vv, aa
        if not self.resample:
            steps = np.diff(self.t)
            got = f"every {steps[0] * 1e3:g} ms" if np.ptp(steps) <= GRID_TOLERANCE * steps[0] else "unevenly"
            raise InvalidParameterError(
                "trajectory period",
                f"{steps.mean() * 1e3:g} ms",
                f"the samples are {got} but the plant's period is {T * 1e3:g} ms; pass resample=True "
                "(--resample) to interpolate them by cubic splines, or run at their period",
            )
        tc = np.clip(tk, 0.0, self.duration)
        inside = (tk <= self.duration)[:, None]
        theta = _cubic_spline(self.t, self.q)(tc)
        if self.v is None:
            sp = _cubic_spline(self.t, self.q)
            vv, aa = sp(tc, 1), (sp(tc, 2) if self.a is None else _spline(self.t, self.a, tc))
        else:
            vv = _spline(self.t, self.v, tc)
            aa = _cubic_spline(self.t, self.v)(tc, 1) if self.a is None else _spline(self.t, self.a, tc)
        return tk, theta, np.where(inside, vv, 0.0), np.where(inside, aa, 0.0)

    def record(self) -> dict:
        return {
            "kind": "samples",
            "source": self.source,
            "sha256": self.sha256,
            "samples": len(self.t),
            "given": "q" + ("v" if self.v is not None else "") + ("a" if self.a is not None else ""),
            "resample": self.resample,
        }

    def __repr__(self) -> str:
        return f"Samples({len(self.t)} samples over {self.duration:g} s, source={self.source!r})"


def _cubic_spline(t, y):
    """scipy's ``CubicSpline`` of ``y`` along axis 0 (scipy imported on first use, its BLAS threads capped)."""
    scipy_linalg()
    from scipy.interpolate import CubicSpline

    return CubicSpline(t, y, axis=0)


def _spline(t, y, tq):
    return _cubic_spline(t, y)(tq)


def samples_reference(samples: Samples, period: float, robot=None, duration: float | None = None) -> Reference:
    """The :class:`Reference` of ``samples`` at ``period`` (configurations from angles when nq != nv)."""
    t, theta, v, a = samples.angles(period, duration)
    if robot is not None and robot.nq != robot.nv:
        q = np.array([robot.from_angles(th) for th in theta])
    else:
        q = theta.copy()
    return Reference(t=t, q=q, v=v, a=a, theta=theta, period=float(period))


# --------------------------------------------------------------------------------------------- files
def _read_table(path: str | Path, robot, what: str) -> tuple[dict[str, np.ndarray], str]:
    """Columns of a CSV (header row) or the arrays of an .npz, and the file's sha256."""
    p = Path(path)
    if not p.exists():
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), "does not exist")
    if not p.is_file():
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), "is not a file")
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise InvalidParameterError(
            f"{what} {str(path)!r}", str(path), f"is {size / 1e6:.0f} MB, more than {MAX_FILE_BYTES / 1e6:g} MB"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), f"cannot be read: {exc.strerror}") from exc
    digest = hashlib.sha256(raw).hexdigest()
    if p.suffix.lower() == ".npz":
        import io
        import zipfile

        try:
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                cols = {k: np.asarray(z[k], dtype=float) for k in z.files if k in ("t", "q", "v", "a")}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise InvalidParameterError(f"{what} {str(path)!r}", str(path), f"is not a readable .npz ({exc})") from exc
        if "t" not in cols or "q" not in cols:
            raise InvalidParameterError(
                f"{what} {str(path)!r}", str(path), "an .npz needs arrays 't' (K,) and 'q' (K, nv) [rad, m]"
            )
        return {k: (c.reshape(-1, 1) if k != "t" and c.ndim == 1 else c) for k, c in cols.items()}, digest
    if p.suffix.lower() != ".csv":
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), "expected a .csv (or .npz for samples) file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), "cannot be read as UTF-8 text") from exc
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) < 3:
        raise InvalidParameterError(f"{what} {str(path)!r}", str(path), "needs a header line and at least 2 rows")
    header = [h.strip() for h in lines[0].split(",")]
    n = robot.nv
    expected = ["t"] + [f"q{j + 1}" for j in range(n)]
    if header[: n + 1] != expected:
        raise InvalidParameterError(
            what, str(path), f"header must start with {','.join(expected)} (robot {robot.name!r} has {n} joints)"
        )
    extra = header[n + 1 :]
    allowed = [[f"v{j + 1}" for j in range(n)], [f"v{j + 1}" for j in range(n)] + [f"a{j + 1}" for j in range(n)], []]
    if extra not in allowed:
        raise InvalidParameterError(
            what, str(path), f"after q{n} the header may only continue with v1..v{n} and then a1..a{n}"
        )
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        cells = ln.split(",")
        if len(cells) != len(header):
            raise InvalidParameterError(
                f"{what} {str(path)!r}", str(path), f"row {i} has {len(cells)} values, the header {len(header)}"
            )
        try:
            rows.append([float(c) for c in cells])
        except ValueError as exc:
            raise InvalidParameterError(f"{what} {str(path)!r}", str(path), f"row {i}: {exc}") from exc
    data = np.array(rows)
    scale = units.file_to_si(robot)  # (nv,): deg -> rad, 1 for prismatic [m]
    cols = {"t": data[:, 0], "q": data[:, 1 : n + 1] * scale}
    if len(extra) >= n:
        cols["v"] = data[:, n + 1 : 2 * n + 1] * scale
    if len(extra) == 2 * n:
        cols["a"] = data[:, 2 * n + 1 : 3 * n + 1] * scale
    return cols, digest


def read_waypoints(path: str | Path, robot) -> Waypoints:
    """:class:`Waypoints` from a CSV ``t,q1,...,qn[,v1,...,vn]``.

    Parameters
    ----------
    path : str or Path
        The CSV file: times [s], positions [deg, m for prismatic joints], optionally velocities [deg/s, m/s]
        (the units of :mod:`pinadapt.units`).
    robot : RobotModel
        The arm the waypoints are for (its joint count and joint types).

    Returns
    -------
    Waypoints
        With ``source`` the path and ``sha256`` the file's digest.
    """
    cols, digest = _read_table(path, robot, "waypoints file")
    if "a" in cols or Path(path).suffix.lower() != ".csv":
        raise InvalidParameterError(
            "waypoints file",
            str(path),
            "a waypoint CSV holds t,q1..qn and optionally v1..vn (use --trajectory-file for samples)",
        )
    wp = Waypoints(cols["t"], cols["q"], cols.get("v"), source=str(path))
    wp.sha256 = digest
    return wp


def read_samples(path: str | Path, robot, *, resample: bool = False) -> Samples:
    """:class:`Samples` from a CSV ``t,q1..qn[,v1..vn[,a1..an]]`` or an .npz of t, q[, v, a].

    Parameters
    ----------
    path : str or Path
        A CSV in deg (m for prismatic joints) and s, or an .npz in SI units.
    robot : RobotModel
        The arm the samples are for (its joint count and joint types).
    resample : bool
        Interpolate to the run's period when the samples are on another grid.

    Returns
    -------
    Samples
        With ``source`` the path and ``sha256`` the file's digest.
    """
    cols, digest = _read_table(path, robot, "trajectory file")
    if cols["q"].shape[1:] != (robot.nv,):
        raise InvalidParameterError(
            "trajectory file", str(path), f"q has shape {cols['q'].shape}, robot {robot.name!r} has {robot.nv} joints"
        )
    s = Samples(cols["t"], cols["q"], cols.get("v"), cols.get("a"), resample=resample, source=str(path))
    s.sha256 = digest
    return s


def file_sha256(path: str | Path) -> str:
    """sha256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
