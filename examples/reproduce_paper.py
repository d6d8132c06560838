"""Reproduce the paper's Section 3 from Python: Table 1, the sensitivity sweeps, the figures and report.md.

Run: python examples/reproduce_paper.py [OUT]   (the same as `pinadapt paper --out OUT --quick`)
"""

import sys

from pinadapt.experiments import run_paper

out = sys.argv[1] if len(sys.argv) > 1 else "results-example"
run = run_paper(out, quick=True, progress=False)
print((run.out / "table1_summary.md").read_text())
for claim in run.claims:
    print(f"[{claim['verdict']:>14}] {claim['claim']}")
