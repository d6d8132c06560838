"""Any URDF arm runs the same controllers: here example-robot-data's UR5 and a URDF file given by path.

Run: python examples/custom_urdf.py
"""

import pinadapt
from pinadapt.model import puma3_urdf_path

for robot in ("ur5", str(puma3_urdf_path())):
    for controller in ("pd", "tvlqr-analytic"):
        result = pinadapt.run(robot=robot, controller=controller, payload=0.5, inertia_scale=None)
        m = pinadapt.compute_metrics(result)
        print(f"{robot[-20:]:>20} {controller:<15} worst joint max |e| = {max(m.max_error_deg):.4f} deg")
