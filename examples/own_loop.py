"""pinadapt's adaptive-residual controller in a loop of one's own, on a plant that is not pinadapt's.

The plant here is a UR5 carrying an unknown 1 kg, integrated by semi-implicit Euler every 2 ms with Pinocchio's
forward dynamics (as a real robot's driver or another simulator would step it); the controller only sees q, v and
answers with a torque through :class:`pinadapt.Tracker`. The motion: three waypoints of our own, then a hold.

Run: python examples/own_loop.py
"""

import numpy as np
import pinocchio as pin

import pinadapt

T = 0.002  # the loop's period [s]
robot = pinadapt.load_robot("ur5")
true_arm = robot.with_payload(1.0)  # what the controller does not know
model, data = true_arm.model, true_arm.model.createData()

waypoints = pinadapt.Waypoints(
    [0.0, 0.6, 1.2],
    np.radians([[0, -90, 90, -90, -90, 0], [30, -70, 70, -70, -60, 20], [-10, -100, 100, -80, -100, -20]]),
)
reference = pinadapt.sample_reference(waypoints, T, robot=robot)
controller = pinadapt.make_controller("adaptive-residual", robot.with_inertia_scale(1.1))  # a 10% inertia error
tracker = pinadapt.Tracker(controller, reference)

q, v = reference.q[0].copy(), np.zeros(robot.nv)
limit = robot.effort_limit
worst = 0.0
steps = reference.steps + 250  # the motion, then 0.5 s holding the last waypoint
for k in range(steps):
    t = k * T
    tau = np.clip(tracker.torque(t, q, v), -limit, limit)  # our drives' limits
    tracker.applied(tau)
    v = v + T * pin.aba(model, data, q, v, tau)  # semi-implicit Euler: velocity first, then position
    q = pin.integrate(model, q, v * T)
    target = reference.q[min(k + 1, reference.steps)]
    worst = max(worst, float(np.abs(robot.difference(target, q)).max()))

print(f"UR5 + 1 kg, own semi-implicit Euler plant at {T * 1e3:g} ms, adaptive-residual through pinadapt.Tracker")
print(f"max |error| over the motion and the hold: {np.degrees(worst):.4f} deg")
print(f"holding after the end: {tracker.holding}; re-plannings: {tracker.replans}")
print(f"torques not reported as applied: {tracker.unreported}")
