"""Analysis of the perturbation model: identified vs analytic A, B, and the validity of the linearization.

Two questions a control engineer asks of the paper's controller:

1. *Did the RLS identify the perturbation model?* :func:`compare_identified` puts the identified A_hat(k),
   B_hat(k) of a run beside the analytic discrete A(k), B(k) of the nominal model (what the controller was told)
   and of the true model with its payload (what it should find), in the controller's units, with the relative
   errors

       e_A(k) = ||A_hat(k) - A(k)||_F / ||A(k)||_F,      e_B(k) = ||B_hat(k) - B(k)||_F / ||B(k)||_F.

   Because A(k) = I + T A_c + O(T^2) is close to the identity, e_A is dominated by I; the error of the *dynamics*
   part, e_A,dyn(k) = ||A_hat(k) - A(k)||_F / ||A(k) - I||_F, says how well the small part that carries the
   physics was found. :func:`pinadapt.run` (``compare=True``, the default) adds these arrays to the diagnostics of
   every run whose controller reports ``A_hat``/``B_hat``.

2. *Is the linear perturbation model valid along the motion?* (the paper's Figures 3-5)
   :func:`linearization_validity` perturbs position, velocity and torque at every sample of the reference and
   compares the first-order term A_c dx + B_c du with the higher-order remainder
   f(x + dx, u + du) - f(x, u) - (A_c dx + B_c du), per joint, in accelerations.

Units: the controller's state is x_s = S x with S = 1 (``si``) or 180/pi (``deg``) for every entry, so its model
is A_s = S A S^-1, B_s = S B (:func:`pinadapt.controllers.analytic.scale_model`). With one factor for every entry
A_s = A: only B (and the torque-related quantities) change with the units.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation as val
from .controllers.analytic import reference_linearization, scale_model
from .controllers.base import state_scale
from .exceptions import InvalidParameterError
from .linearization import DISCRETIZATIONS
from .model import RobotModel
from .result import SimulationResult
from .trajectory import Reference

#: Longest run compared sample by sample; longer runs are decimated to at most this many samples.
MAX_SAMPLES = 5000


def model_torques(model: RobotModel, reference: Reference, indices=None) -> np.ndarray:
    """tau(k) = RNEA of ``model`` along the reference (the torques that keep *this* model on it), (M, n) [N m]."""
    idx = np.arange(len(reference.t)) if indices is None else np.asarray(indices, dtype=int)
    return np.array([model.rnea(reference.q[k], reference.v[k], reference.a[k]) for k in idx]).reshape(len(idx), -1)


def linearize_along(
    model: RobotModel,
    reference: Reference,
    *,
    tau: np.ndarray | None = None,
    method: str = "zoh",
    units: str = "si",
    indices=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic discrete A(k), B(k) of ``model`` along ``reference``, in the controller's units.

    Parameters
    ----------
    model : the model to linearize (nominal, or the true one with its payload).
    reference : the run's reference.
    tau : (N+1, n) torques of the linearization points [N m]; default the model's own RNEA along the reference,
        so that (x_d(k), tau(k)) is a point of *its* dynamics.
    method : ``zoh`` (exact for the held torque; what the plant does) or ``euler`` (the paper's Eq. 6).
    units : ``si`` or ``deg``.
    indices : sample indices (default every sample 0..N).

    Returns
    -------
    A : (M, 2n, 2n), B : (M, 2n, n) in the controller's units (A_s = S A S^-1, B_s = S B).
    """
    val.choice("discretization", method, DISCRETIZATIONS)
    S = state_scale(model.nv, units)
    if tau is None:
        tau = model_torques(model, reference)
    A, B = reference_linearization(model, reference, np.asarray(tau, dtype=float), method, indices)
    return scale_model(A, B, S)


def relative_error(X_hat: np.ndarray, X: np.ndarray, X_ref: np.ndarray | None = None) -> np.ndarray:
    """||X_hat(k) - X(k)||_F / ||X_ref(k)||_F over a stack (M, a, b) (X_ref defaults to X); NaN where X_hat is."""
    den = np.linalg.norm(X if X_ref is None else X_ref, axis=(-2, -1))
    return np.linalg.norm(X_hat - X, axis=(-2, -1)) / den


def sample_indices(N: int, max_samples: int | None = MAX_SAMPLES) -> np.ndarray:
    """0, s, 2s, ... < N with the smallest stride s that gives at most ``max_samples`` samples (None: all)."""
    if max_samples is None or N <= max_samples:
        return np.arange(N)
    stride = math.ceil(N / val.integer("max_samples", max_samples, low=1))
    return np.arange(0, N, stride)


def reference_of(result: SimulationResult, robot: RobotModel | None = None) -> Reference:
    """The reference of a run, rebuilt from the arrays the result keeps."""
    q = result.q_ref
    if robot is not None and robot.nq != robot.nv:
        theta = np.array([robot.to_angles(qk) for qk in q])
    else:
        theta = q.copy()
    return Reference(t=result.t, q=q, v=result.v_ref, a=result.a_ref, theta=theta, period=result.period)


def compare_identified(
    result: SimulationResult,
    true_robot: RobotModel,
    nominal: RobotModel,
    reference: Reference | None = None,
    *,
    method: str = "zoh",
    max_samples: int | None = MAX_SAMPLES,
) -> dict[str, np.ndarray]:
    """The identified A_hat, B_hat of a run beside the analytic ones of the nominal and of the true model.

    Parameters
    ----------
    result : a run whose diagnostics hold ``A_hat`` (N, 2n, 2n) and ``B_hat`` (N, 2n, n) in the controller's
        units (``result.settings['units']``, default ``si``).
    true_robot : the plant's model (with its payload); linearized about its own torques RNEA_true(q_d, qd_d, qdd_d).
    nominal : the controller's model; linearized about the nominal torques u_n(k) = RNEA_nom(q_d, qd_d, qdd_d),
        the point the controller's perturbation model is defined about (as ``onestep-analytic`` does).
    reference : the run's reference (default: rebuilt from the result).
    method : ``zoh`` or ``euler``.
    max_samples : decimate runs longer than this (default :data:`MAX_SAMPLES`; None: every step).

    Returns
    -------
    dict of arrays, leading axis M (M = N unless decimated), controller units:

    ``k`` (M,) the steps compared; ``t`` (M,) their times [s];
    ``A_hat``, ``B_hat`` the identified models at those steps;
    ``A_nom``, ``B_nom``, ``A_true``, ``B_true`` (M, 2n, 2n) / (M, 2n, n) the analytic ones;
    ``A_rel_err_true``, ``B_rel_err_true``, ``A_rel_err_nom``, ``B_rel_err_nom`` (M,) the relative Frobenius
    errors of the identified model against each;
    ``A_dyn_rel_err_true`` (M,) ||A_hat - A_true||_F / ||A_true - I||_F, the error relative to the dynamics part;
    ``A_rel_err_nom_vs_true``, ``B_rel_err_nom_vs_true`` (M,) the nominal model's own error (the baseline: an
    identified model worse than this has learnt nothing the controller did not already know);
    ``bias_true`` (M, 2n) the affine term B_true (u_n - tau_true) of the true perturbation dynamics about the
    nominal torques, x(k+1) = A x(k) + B du(k) + bias(k), which the paper's linear model has no column for.
    """
    diag = result.diagnostics
    if "A_hat" not in diag or "B_hat" not in diag:
        raise InvalidParameterError("result", result.controller, "its diagnostics hold no A_hat/B_hat")
    units = str(result.settings.get("units", "si"))
    ref = reference_of(result, nominal) if reference is None else reference
    A_hat_all, B_hat_all = np.asarray(diag["A_hat"]), np.asarray(diag["B_hat"])
    N = A_hat_all.shape[0]
    k = sample_indices(N, max_samples)
    u_n = model_torques(nominal, ref)  # (N+1, n) the controller's nominal torques
    tau_true = model_torques(true_robot, ref)  # (N+1, n) the torques that keep the true arm on the reference
    A_nom, B_nom = linearize_along(nominal, ref, tau=u_n, method=method, units=units, indices=k)
    A_true, B_true = linearize_along(true_robot, ref, tau=tau_true, method=method, units=units, indices=k)
    A_hat, B_hat = A_hat_all[k], B_hat_all[k]
    eye = np.eye(A_true.shape[-1])
    bias = np.einsum("kij,kj->ki", B_true, u_n[k] - tau_true[k])  # (M, 2n)
    return {
        "k": k,
        "t": ref.t[k],
        "A_hat": A_hat,
        "B_hat": B_hat,
        "A_nom": A_nom,
        "B_nom": B_nom,
        "A_true": A_true,
        "B_true": B_true,
        "A_rel_err_true": relative_error(A_hat, A_true),
        "B_rel_err_true": relative_error(B_hat, B_true),
        "A_rel_err_nom": relative_error(A_hat, A_nom),
        "B_rel_err_nom": relative_error(B_hat, B_nom),
        "A_dyn_rel_err_true": relative_error(A_hat, A_true, A_true - eye),
        "A_rel_err_nom_vs_true": relative_error(A_nom, A_true),
        "B_rel_err_nom_vs_true": relative_error(B_nom, B_true),
        "bias_true": bias,
    }


#: Keys of :func:`compare_identified` that :func:`add_comparison` copies into a result's diagnostics (A_hat and
#: B_hat are there already), renamed where a plain name would be ambiguous.
_DIAGNOSTIC_KEYS = {"k": "compare_k", "t": "compare_t"}


def add_comparison(
    result: SimulationResult,
    true_robot: RobotModel,
    nominal: RobotModel,
    reference: Reference | None = None,
    **options,
) -> SimulationResult:
    """Add :func:`compare_identified`'s arrays to ``result.diagnostics`` (in place) and return the result.

    Keys: ``compare_k``, ``compare_t`` (the steps compared; every step unless the run is longer than
    ``max_samples``), ``A_nom``, ``B_nom``, ``A_true``, ``B_true``, ``A_rel_err_true``, ``B_rel_err_true``,
    ``A_rel_err_nom``, ``B_rel_err_nom``, ``A_dyn_rel_err_true``, ``A_rel_err_nom_vs_true``,
    ``B_rel_err_nom_vs_true``, ``bias_true``.
    """
    cmp = compare_identified(result, true_robot, nominal, reference, **options)
    for key, value in cmp.items():
        if key in ("A_hat", "B_hat"):
            continue
        result.diagnostics[_DIAGNOSTIC_KEYS.get(key, key)] = value
    return result


def identified_vs_analytic(result: SimulationResult, setup=None) -> dict[str, np.ndarray]:
    """The identified A_hat, B_hat of any run of an identifying controller beside the analytic A, B.

    Taken from the run's diagnostics when it was made with ``compare=True`` (:func:`pinadapt.run`'s default),
    else computed by :func:`compare_identified` with the models of ``setup`` (anything with ``true_robot``,
    ``nominal`` and ``reference``, e.g. :func:`pinadapt.build`'s), or rebuilt from the settings the run recorded.

    Parameters
    ----------
    result : SimulationResult
        A run of an identifying controller (``A_hat``, ``B_hat`` in its diagnostics).
    setup : Setup, optional
        The run's models and reference (needed for a run of :func:`pinadapt.simulate`).

    Returns
    -------
    dict of str to ndarray
        Keys as :func:`compare_identified`'s: the steps ``k``, times ``t`` [s], ``A_hat``, ``A_true``,
        ``A_rel_err_true`` (dimensionless), ...

    Raises
    ------
    InvalidParameterError
        For a run that identifies nothing, or one made by :func:`pinadapt.simulate` (which records no robot)
        without ``setup``.
    """
    from .experiments import identified

    d = result.diagnostics
    if "A_hat" not in d or "B_hat" not in d:
        raise InvalidParameterError("result", result.controller, "its controller identifies no A_hat/B_hat")
    if setup is None and "A_true" not in d and "robot" not in result.settings:
        raise InvalidParameterError(
            "result",
            result.controller,
            "records no robot (made by simulate()): pass setup=..., or simulate(..., compare=True)",
        )
    cmp = identified.comparison(result, setup)
    assert cmp is not None  # A_hat and B_hat are there
    if "k" not in cmp and "compare_k" in cmp:
        cmp["k"] = cmp["compare_k"]
    return cmp


def linearization_validity(
    model: RobotModel,
    reference: Reference,
    dq_deg=1.0,
    dv_deg=None,
    dtau=1.0,
    *,
    tau: np.ndarray | None = None,
    stride: int = 1,
) -> dict[str, np.ndarray]:
    """First-order term vs higher-order terms of the linearization along a reference (the paper's Figs. 3-5).

    At each sample k of the reference the state x = (q_d, qd_d) and the torque u = tau(k) (default: the model's
    RNEA, so f(x, u) = qdd_d) are perturbed by dx = (dq, dv), du = dtau, and

        first_order  = A_c dx + B_c du                              (the perturbation model, Eq. 5)
        higher_order = f(x + dx, u + du) - f(x, u) - first_order    (what Eq. 5 neglects)

    are returned in joint accelerations (the lower half of the state derivative; the upper half, d/dt q = v, is
    linear and has no remainder). The paper perturbs "position, velocity and torque" by "one degree for all
    joints"; the size of its torque perturbation is not printed: ``dtau`` is ours.

    Parameters
    ----------
    model : RobotModel; reference : Reference.
    dq_deg : float or (n,), position perturbation [deg] (default 1 deg on every joint).
    dv_deg : float or (n,), velocity perturbation [deg/s] (default: the same numbers as ``dq_deg``).
    dtau : float or (n,), torque perturbation [N m] (default 1 N m on every joint); 0 to leave the torque alone.
    tau : (N+1, n) torques of the linearization points (default the model's RNEA along the reference).
    stride : use every ``stride``-th sample.

    Returns
    -------
    dict with ``t`` (M,) [s], and (M, n) arrays [rad/s^2]: ``first_order``, ``higher_order`` for the joint
    perturbation, and ``first_order_q``/``higher_order_q``, ``..._v``, ``..._tau`` for each perturbation alone;
    ``ratio`` (n,) = max_k |higher_order| / max_k |first_order| per joint.
    """
    n = model.nv
    dq = np.radians(_per_joint("dq_deg", dq_deg, n))
    dv = np.radians(_per_joint("dv_deg", dq_deg if dv_deg is None else dv_deg, n))
    du = _per_joint("dtau", dtau, n)
    idx = np.arange(0, len(reference.t), val.integer("stride", stride, low=1))
    taus = model_torques(model, reference, idx) if tau is None else np.asarray(tau, dtype=float)[idx]
    parts = {"": (dq, dv, du), "_q": (dq, 0 * dv, 0 * du), "_v": (0 * dq, dv, 0 * du), "_tau": (0 * dq, 0 * dv, du)}
    out = {f"{kind}{p}": np.empty((len(idx), n)) for p in parts for kind in ("first_order", "higher_order")}
    for i, k in enumerate(idx):
        q, v, u = reference.q[k], reference.v[k], taus[i]
        A_c, B_c = model.linearize(q, v, u)  # Eq. (5) at (x_n, u_n)
        a0 = model.aba(q, v, u)  # f(x, u), acceleration part
        for p, (eq, ev, eu) in parts.items():
            first = A_c[n:] @ np.concatenate((eq, ev)) + B_c[n:] @ eu
            total = model.aba(model.integrate(q, eq), v + ev, u + eu) - a0
            out["first_order" + p][i] = first
            out["higher_order" + p][i] = total - first
    out["t"] = reference.t[idx]
    out["ratio"] = np.max(np.abs(out["higher_order"]), axis=0) / np.max(np.abs(out["first_order"]), axis=0)
    return out


def _per_joint(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.full(n, val.scalar(name, arr)) if arr.ndim == 0 else val.vector(name, arr, n)


__all__ = [
    "identified_vs_analytic",
    "MAX_SAMPLES",
    "add_comparison",
    "compare_identified",
    "linearization_validity",
    "linearize_along",
    "model_torques",
    "reference_of",
    "relative_error",
    "sample_indices",
]
