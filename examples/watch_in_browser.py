"""Write one self-contained HTML animation of a run (plays offline in a browser), then, if asked, serve it live.

Run: python examples/watch_in_browser.py [--live]
"""

import sys

import pinadapt
from pinadapt.viewer import LiveViewer, html_from_result

robot = pinadapt.load_robot("puma3")
result = pinadapt.run(controller="adaptive-residual", payload=2.3)
path = html_from_result(result, robot, "puma3_adaptive_residual.html")
print(f"wrote {path}: open it in a browser (no server, no network needed)")

if "--live" in sys.argv:
    with LiveViewer(robot) as viewer:  # meshcat on 127.0.0.1 only
        viewer.play(result.t, result.q_true, result.q_ref, speed=0.5, loop=True)
        print(f"live view: {viewer.url}  (Enter to stop)")
        input()
