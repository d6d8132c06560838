"""pinadapt.blas: when the environment already starts every BLAS library at the limit."""

from __future__ import annotations

import pytest

from pinadapt import blas


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "BLIS_NUM_THREADS": "1"}, True),
        ({"OMP_NUM_THREADS": "1"}, True),  # every library falls back on OpenMP's variable
        ({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "2"}, False),  # OpenBLAS's own comes first
        ({"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "BLIS_NUM_THREADS": "1"}, True),
        ({"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}, False),  # BLIS would start with its own count
        ({"GOTO_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "BLIS_NUM_THREADS": "1"}, True),
        ({"OMP_NUM_THREADS": "one"}, False),
        ({"OMP_NUM_THREADS": " "}, False),
        ({}, False),
    ],
)
def test_environment_limits(monkeypatch, env, expected):
    for names in blas.THREAD_VARIABLES:
        for name in (*names, "OMP_NUM_THREADS"):
            monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert blas.environment_limits(1) is expected
    assert blas.environment_limits(2) is (env.get("OMP_NUM_THREADS") == "2" and len(env) == 1)
