"""The paper's Section 3 as code: Table 1, the sensitivity sweeps, the claims and the report.

One concept per module:

- :mod:`.paper_values`: the numbers the paper prints (Table 1, the settings), in one place, with the citation;
- :mod:`.runner`: the controllers compared (:data:`ALL_SPECS`), one closed-loop :class:`Case`, running many;
- :mod:`.table1`: Table 1's cases, rows and files; :mod:`.sensitivity`: the sweeps;
- :mod:`.explain`: the PD's error predicted from the model mismatch; :mod:`.identified`: identified vs analytic;
- :mod:`.claims`: the paper's claims and their computed verdicts; :mod:`.report`: ``report.md``;
- :mod:`.reproduce`: :func:`run_paper`, all of it (``pinadapt paper``).

>>> from pinadapt.experiments import run_paper
>>> run = run_paper("results/", quick=True)          # doctest: +SKIP
>>> [c["verdict"] for c in run.claims]               # doctest: +SKIP
"""

from .paper_values import CITATION, PAYLOADS, TABLE1, paper_rows
from .reproduce import PaperRun, run_paper
from .runner import ALL_SPECS, Case, CaseResult, ControllerSpec, available_specs, run_case, run_cases

__all__ = [
    "ALL_SPECS",
    "CITATION",
    "Case",
    "CaseResult",
    "ControllerSpec",
    "PAYLOADS",
    "PaperRun",
    "TABLE1",
    "available_specs",
    "paper_rows",
    "run_case",
    "run_cases",
    "run_paper",
]
