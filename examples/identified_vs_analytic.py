"""The paper's identified perturbation model A, B against Pinocchio's analytic linearization along the motion.

Only public API: :func:`pinadapt.run` records the comparison (``compare=True``, the default) and
:func:`pinadapt.identified_vs_analytic` returns it for any run of an identifying controller.

Run: python examples/identified_vs_analytic.py
"""

import numpy as np

import pinadapt

result = pinadapt.run(controller="adaptive", payload=2.3, options={"units": "deg"})
cmp = pinadapt.identified_vs_analytic(result)  # the true plant's exact (ZOH) A, B beside the identified ones
for k in (100, 500, 900):
    i = int(np.searchsorted(cmp["k"], k))
    print(
        f"t = {cmp['t'][i]:.2f} s  |A_hat - A|/|A| = {cmp['A_rel_err_true'][i]:9.3g}   "
        f"|B_hat - B|/|B| = {cmp['B_rel_err_true'][i]:9.3g}"
    )
