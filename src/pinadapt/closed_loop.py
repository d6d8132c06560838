"""The closed loop of the paper's Figure 2: one controller against one plant along one reference.

Data flows one way: reference -> controller -> plant -> result. :func:`simulate` steps a given controller on a given
plant; :mod:`pinadapt.runs` builds both (and the reference) from :class:`pinadapt.SimulationSettings`.
"""

from __future__ import annotations

import math
import time
from itertools import chain, repeat

import numpy as np

from . import validation as val
from .controllers import Controller
from .controllers.base import filler
from .exceptions import DivergenceError, InvalidParameterError
from .plant import Plant
from .result import SimulationResult
from .trajectory import Reference, check_reference

#: A run stops as diverged when a joint error exceeds this [rad] (90 deg: far outside any linearization).
ERROR_BOUND = math.pi / 2


def simulate(
    controller: Controller,
    plant: Plant,
    reference: Reference,
    *,
    settings: dict | None = None,
    error_bound: float = ERROR_BOUND,
    compare: bool = False,
    delay: int = 0,
) -> SimulationResult:
    """Run ``controller`` on ``plant`` along ``reference`` from the reference's initial state.

    The low-level loop (:func:`pinadapt.run` builds everything from settings and records them). The plant
    starts at the reference's first sample; each period k the controller gets the measured state, the plant
    applies the (possibly clipped) torque over one period, and the controller is told what was applied. A
    non-finite torque or state, or an error beyond ``error_bound``, stops the run with ``diverged`` set and a
    ``reason``; the arrays then hold NaN after the last good step, never silently.

    With ``delay`` = D >= 0 whole periods, ``compute(k, q, v)`` receives the state measured at step k - D (the
    measurement of step 0, the initial state, for k < D); the torque it returns is held over [kT, (k+1)T) and
    ``observe(k, tau)`` gets the torque applied at step k. The result's ``error`` is that of the true state at
    each sample (what the metrics and the divergence bound read); ``error_measured`` that of the measurement.

    Parameters
    ----------
    controller : Controller
        Reset on ``reference`` here; its model must have the plant robot's nq and nv.
    plant : Plant
        The true arm; reset to the reference's first sample here.
    reference : Reference
        Sampled at the plant's period (to 1e-6 of it), with the plant robot's nq and nv columns.
    settings : dict, optional
        Recorded in the result's settings after the controller's own.
    error_bound : float
        A joint error [rad] beyond which the run stops as diverged (> 0; ``inf`` for no bound).
    compare : bool
        Add the identified-vs-analytic A, B comparison (:func:`pinadapt.analysis.add_comparison`: the plant's
        robot as the true model, the controller's as the nominal) to an identifying controller's diagnostics.
    delay : int
        Measurement delay D in whole periods, >= 0.

    Returns
    -------
    SimulationResult
        States [rad, rad/s], torques [N m], errors [rad], the controller's diagnostics and per-step compute
        times [s].

    Raises
    ------
    InvalidParameterError
        For a reference, controller model and plant that do not fit together, a bound <= 0 or NaN, or a
        negative delay (before the run).
    """
    if not error_bound > 0:  # NaN would switch the divergence check off
        raise InvalidParameterError("error_bound", error_bound, "must be > 0 [rad] (inf for no bound)")
    delay = val.integer("delay", delay)
    robot = plant.robot
    check_reference(reference, robot, getattr(plant, "period", None))
    cm = getattr(controller, "model", None)
    if cm is not None and (cm.nq, cm.nv) != (robot.nq, robot.nv):
        raise InvalidParameterError(
            "controller",
            controller.name,
            f"its model has nq = {cm.nq}, nv = {cm.nv}, the plant's robot {robot.name!r} nq = {robot.nq}, "
            f"nv = {robot.nv}",
        )
    N = reference.steps
    nq, nv = robot.nq, robot.nv
    X_true = np.full((N + 1, nq + nv), np.nan)  # [q_true | v_true], filled from the plant's stacked state
    tau = np.full((N, nv), np.nan)
    tau_cmd = np.full((N, nv), np.nan)
    tau_ff = np.full((N, nv), np.nan)
    tau_fb = np.full((N, nv), np.nan)
    sat = np.zeros((N, nv), dtype=bool)
    times = [math.nan] * N  # per-step compute times [s], a list (a float into a list costs less than into an array)
    err = np.full((N + 1, nv), np.nan)  # of the true state
    # Without noise or quantization the measurement is the true state: the controller is handed read-only views of
    # the rows of X_true, and q, v are their copies at the end; otherwise a copy of the measurement recorded.
    exact = type(plant).measure is Plant.measure and plant.quantization is None and plant.noise_std is None
    rows = 0 if exact else N + 1  # the measured arrays are filled in the loop only when they differ from the truth
    X_meas = np.full((rows, nq + nv), np.nan)  # [q | v] measured
    err_m = np.full((rows, nv), np.nan)  # of the measurement (the true state's when exact)
    X_seen = X_true.view()
    X_seen.flags.writeable = False
    stacked = isinstance(plant, Plant)  # Plant.state; any other plant is read through q and v
    # Plant.step itself (not a subclass's): the plant writes the applied torque, the mask and the new state straight
    # into their records (Plant.step_into, the same numbers), so that row k of X_true is the state at step k
    into = stacked and type(plant).step is Plant.step
    # the controller writes its two torques into their rows (Controller.compute_into), unless a subclass overrides
    # only compute
    fill = filler(controller)

    plant.reset(reference.q[0], reference.v[0])
    controller.reset(reference)
    if into:
        X_true[0] = plant.state
    diverged, reason, k, stepped = False, "", 0, 0
    same = nq == nv
    q_ref = reference.q
    # Checks without reductions: with d = x - [q_d; v_d], d . d = |e|^2 + |de|^2 is NaN or inf if an entry of x is
    # not finite, and max_j |e_j| > bound only if d . d > bound^2 (1 - 1e-10) (the dot's rounding is ~n 1e-16
    # relative): the exact checks (check_state) run only then (and for bounds outside [1e-100, 1e100], whose square
    # could under/overflow). x . 0 is NaN iff an entry of x is not finite.
    X_ref = np.hstack((q_ref, reference.v)) if same else q_ref  # (the latter unused)
    d = np.empty(nq + nv)
    zx, zv = np.zeros(nq + nv), np.zeros(nv)
    bound2 = error_bound * error_bound * (1.0 - 1e-10) if 1e-100 <= error_bound <= 1e100 else -math.inf

    def check_state(k: int, x: np.ndarray, e: np.ndarray) -> None:
        if not math.isfinite(x.dot(zx)):
            raise DivergenceError(k, "the plant's state is not finite")
        if not e.dot(e) <= bound2:
            worst = float(np.abs(e).max())
            if worst > error_bound:
                j = int(np.argmax(np.abs(e)))
                raise DivergenceError(
                    k,
                    f"joint {robot.joint_names[j]!r} error {math.degrees(worst):.1f} deg exceeds the bound "
                    f"{math.degrees(error_bound):.1f} deg",
                )

    isfinite = math.isfinite
    step, measure, step_into = plant.step, plant.measure, plant.step_into
    # the default observe ignores the torque: not called
    observe = None if type(controller).observe is Controller.observe else controller.observe
    add, subtract = np.add, np.subtract
    perf = time.perf_counter
    # The rows of step k, as the arrays' own iterators hand them out (no indexing per step): the state x(k), the next
    # state's row, the two torques, the command, the stacked reference and what the controller is handed (the state
    # measured at k, or none when it is delayed or a copy of a measurement), and step N with its state only.
    seen = X_seen if exact and delay == 0 else repeat(None)
    periods = chain(
        zip(range(N), X_true, X_true[1:], tau_ff, tau_fb, tau_cmd, X_ref, seen, strict=False),  # N steps
        [(N, X_true[N], None, None, None, None, X_ref[N], None)],
    )
    t_start = perf()
    try:
        for k, x, x_next, ff, fb, cmd, x_ref, xm in periods:
            if not into:
                if stacked:
                    x[...] = plant.state
                else:
                    x[:nq], x[nq:] = plant.q, plant.v
            if not exact:
                m = X_meas[k]
                m[:nq], m[nq:] = measure()
                if same:
                    subtract(m[:nq], q_ref[k], err_m[k])
                else:
                    err_m[k] = robot.difference(q_ref[k], m[:nq])
            if same:  # the error rows are written after the loop: err = q_true - q_d
                subtract(x, x_ref, d)
                if not d.dot(d) <= bound2:
                    check_state(k, x, d[:nq])
            else:
                e = err[k]
                e[...] = robot.difference(q_ref[k], x[:nq])
                check_state(k, x, e)
            if k == N:
                break
            if xm is None:  # the step whose measurement the controller gets
                j = k - delay if k > delay else 0
                xm = X_seen[j] if exact else X_meas[j].copy()
            t0 = perf()
            fill(k, xm, ff, fb)
            times[k] = perf() - t0
            add(ff, fb, cmd)
            if into:  # tau[k], sat[k] written only if clipped; None (nothing done) for a non-finite torque
                applied = step_into(cmd, x_next, tau, sat, k)
                if applied is None:
                    raise DivergenceError(k, f"the controller returned a non-finite torque {cmd}")
            else:
                if not isfinite(cmd.dot(zv)):
                    raise DivergenceError(k, f"the controller returned a non-finite torque {cmd}")
                applied, s = step(cmd)
                tau[k], sat[k] = applied, s
            stepped = k + 1
            if observe is not None:
                observe(k, applied)
    except DivergenceError as exc:
        diverged, reason = True, f"step {exc.step} (t = {exc.step * reference.period:.4f} s): {exc.reason}"
    except np.linalg.LinAlgError as exc:
        diverged, reason = True, f"step {k} (t = {k * reference.period:.4f} s): linear algebra failed: {exc}"
    step_time = np.array(times)
    if into:  # the rows the plant did not clip: the applied torque is the command
        kept = ~sat[:stepped].any(axis=1)
        tau[:stepped][kept] = tau_cmd[:stepped][kept]
    if diverged and k < N:  # step k did not complete: nothing of it is recorded
        tau_cmd[k] = tau_ff[k] = tau_fb[k] = np.nan
    if same:  # the rows of the states the loop checked, k included
        np.subtract(X_true[: k + 1, :nq], q_ref[: k + 1], out=err[: k + 1])
    wall = perf() - t_start
    steps = k if diverged else N
    q_true, v_true = X_true[:, :nq].copy(), X_true[:, nq:].copy()
    if exact:
        q, v, err_m = q_true.copy(), v_true.copy(), err.copy()
    else:
        q, v = X_meas[:, :nq].copy(), X_meas[:, nq:].copy()
    diag = controller.diagnostics()
    recorded = {"controller": controller.name, **controller.settings(), **(settings or {})}
    res = SimulationResult(
        t=reference.t.copy(),
        q=q,
        v=v,
        q_true=q_true,
        v_true=v_true,
        q_ref=reference.q.copy(),
        v_ref=reference.v.copy(),
        a_ref=reference.a.copy(),
        tau=tau,
        tau_cmd=tau_cmd,
        tau_ff=tau_ff,
        tau_fb=tau_fb,
        saturated=sat,
        error=err,
        error_measured=err_m,
        diagnostics=diag,
        settings=recorded,
        diverged=diverged,
        reason=reason,
        steps=steps,
        wall_time_s=wall,
        step_time_s=step_time,
    )
    if compare and "A_hat" in diag and "B_hat" in diag:
        from . import analysis

        analysis.add_comparison(res, robot, controller.model, reference)
    return res
