"""Shared fixtures: the paper's PUMA (loaded once) and a hand-made run log with known contents."""

from __future__ import annotations

import os

# Small matrices: threaded BLAS only costs here (a 24x24 expm is ~9x slower with 2 threads on this 2-core machine).
# Set before numpy is first imported; an explicit setting in the environment wins.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from pinadapt import SimulationResult, load_robot  # noqa: E402


@pytest.fixture(scope="session")
def puma():
    """The 3-joint PUMA of ``robots/puma3.urdf`` (tests must not modify it: take ``.copy()`` first)."""
    return load_robot("puma3")


def hand_result(error_deg, tau, saturated=None, *, period: float = 0.1, settings: dict | None = None, **fields):
    """A :class:`SimulationResult` built from an error log [deg] (N+1, n) and a torque log [N m] (N, n).

    The reference is zero, so the measured q equals the error; every other array is consistent with that.
    """
    e = np.radians(np.asarray(error_deg, dtype=float))  # (N+1, n) [rad]
    tau = np.asarray(tau, dtype=float)  # (N, n) [N m]
    N, n = tau.shape
    assert e.shape == (N + 1, n)
    sat = np.zeros((N, n), dtype=bool) if saturated is None else np.asarray(saturated, dtype=bool)
    zeros = np.zeros((N + 1, n))
    base = dict(
        t=np.arange(N + 1) * period,
        q=e.copy(),
        v=zeros.copy(),
        q_true=e.copy(),
        v_true=zeros.copy(),
        q_ref=zeros.copy(),
        v_ref=zeros.copy(),
        a_ref=zeros.copy(),
        tau=tau,
        tau_cmd=tau.copy(),
        tau_ff=tau.copy(),
        tau_fb=np.zeros_like(tau),
        saturated=sat,
        error=e,
        settings=dict(settings or {}),
        steps=N,
        step_time_s=np.full(N, 1e-5),
    )
    base.update(fields)
    return SimulationResult(**base)


@pytest.fixture
def make_result():
    """The factory :func:`hand_result`."""
    return hand_result


def pytest_addoption(parser):
    parser.addoption(
        "--nudge-ulp",
        type=int,
        default=0,
        metavar="N",
        help="start every simulation with q0 moved by N ulp (+N, -N, ... by joint): a stand-in for another machine's "
        "rounding; CI runs the 'rounding' tests with 1 and 2",
    )


@pytest.fixture(autouse=True)
def _nudge_start_state(request, monkeypatch):
    """Apply ``--nudge-ulp`` to every simulation of the test (see ``tests/replicas.py``)."""
    from replicas import set_base_nudge

    set_base_nudge(monkeypatch, request.config.getoption("--nudge-ulp"))
