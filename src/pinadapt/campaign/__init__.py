"""Robustness campaigns: every controller on many drawn plants, on a local process pool or a Dask cluster.

A campaign is data (:mod:`pinadapt.campaign.spec`: a TOML file or a dict); :func:`run` simulates every case x
controller once, streams the rows to ``results.jsonl``, resumes an interrupted campaign, and writes the summary,
the CSV and the figures (:mod:`pinadapt.campaign.report`).

>>> from pinadapt import campaign
>>> res = campaign.run("examples/campaign_puma.toml", "out", cases=4)      # doctest: +SKIP
>>> res.summary["controllers"][0]["worst_error_deg"]                        # doctest: +SKIP
"""

from .cases import run_batch, run_case
from .execute import SCHEDULER_TIMEOUT, CampaignResult, batch_size, batch_sizes, check, default_workers, read_rows, run
from .report import importance, summarize, write_reports
from .spec import Distribution, Spec, SpecError, case_seed, case_stream, draw_case, load, parse, settings_for

__all__ = [
    "SCHEDULER_TIMEOUT",
    "CampaignResult",
    "Distribution",
    "Spec",
    "SpecError",
    "batch_size",
    "batch_sizes",
    "case_seed",
    "case_stream",
    "check",
    "default_workers",
    "draw_case",
    "importance",
    "load",
    "parse",
    "read_rows",
    "run",
    "run_batch",
    "run_case",
    "settings_for",
    "summarize",
    "write_reports",
]
