"""The paper's identified perturbation model A, B against Pinocchio's analytic linearization along the motion.

Run: python examples/identified_vs_analytic.py
"""

import numpy as np

import pinadapt
from pinadapt.controllers.analytic import reference_linearization, scale_model
from pinadapt.controllers.base import state_scale

setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive", payload=2.3, options={"units": "deg"}))
result = pinadapt.simulate(setup.controller, setup.plant, setup.reference)

# The true plant's exact (ZOH) discrete linearization along the reference, in the controller's units (deg).
u_true = np.array(
    [
        setup.true_robot.rnea(q, v, a)
        for q, v, a in zip(setup.reference.q, setup.reference.v, setup.reference.a, strict=True)
    ]
)
A, B = reference_linearization(setup.true_robot, setup.reference, u_true, "zoh")
A, B = scale_model(A, B, state_scale(setup.true_robot.nv, "deg"))
A_hat, B_hat = result.diagnostics["A_hat"], result.diagnostics["B_hat"]
for k in (100, 500, 900):
    eA = np.linalg.norm(A_hat[k] - A[k]) / np.linalg.norm(A[k])
    eB = np.linalg.norm(B_hat[k] - B[k]) / np.linalg.norm(B[k])
    print(f"t = {result.t[k]:.2f} s  |A_hat - A|/|A| = {eA:9.3g}   |B_hat - B|/|B| = {eB:9.3g}")
