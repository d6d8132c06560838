"""The 3-joint PUMA of Lee & Chung (1982), Section 3: the one table of its parameters.

Every number about the paper's arm lives here: the URDF generator (`scripts/make_puma3_urdf.py`), the tests'
closed-form Lagrange-Euler oracle and the paper report all read this module, so a change is made in one place.

Frames are standard Denavit-Hartenberg: ``T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; DH frame 0 is
the base with z up. The paper's joint angles are the DH angles themselves (no offsets): at (45, 0, 90) deg the arm
is fully stretched, link 2 horizontal along x_1 and link 3 (along z_3) continuing it.

Sources
-------
- Lee, C.S.G. & Chung, M.J., *An Adaptive Control Strategy for Computer-Based Manipulators*, RDS-TR-10-82,
  University of Michigan, 1982, Section 3: d_1, a_2, d_2, masses, inertias, centres of mass, g.
- Armstrong, Khatib & Burdick, *The Explicit Dynamic Model and Inertial Parameters of the PUMA 560 Arm*,
  ICRA 1986, Table 7: rated joint torques used as effort limits.
"""

from __future__ import annotations

import math

#: Standard DH parameters per joint: (d [m], a [m], alpha [rad]); theta_i is the joint angle q_i.
DH: tuple[tuple[float, float, float], ...] = (
    (0.664, 0.0, -math.pi / 2),
    (0.1495, 0.432, 0.0),
    (0.0, 0.0, math.pi / 2),
)

#: Link masses m_i [kg].
MASSES: tuple[float, float, float] = (2.27, 15.91, 11.36)

#: Principal moments of inertia about each link's centre of mass, in DH frame i axes: (Ixx, Iyy, Izz) [kg m^2].
INERTIAS: tuple[tuple[float, float, float], ...] = (
    (0.0071, 0.0267, 0.0267),
    (0.1000, 0.7300, 0.8025),
    (0.0222, 0.2160, 0.2245),
)

#: Centre of mass s_i of link i in DH frame i [m] (the paper's s-bar_i).
COMS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.073),
    (-0.432, 0.0, 0.0),
    (0.0, 0.0, 0.1),
)

#: Gravitational acceleration [m/s^2] (the paper's g = 9.8062), acting along -z of the base.
GRAVITY: float = 9.8062

#: Length of link 3 [m]: the paper assumes it is 0.5 m long; the ``tool`` frame sits at its end.
LINK3_LENGTH: float = 0.5

#: Tool frame position in DH frame 3 [m]: where the unknown payload sits by default.
TOOL_OFFSET: tuple[float, float, float] = (0.0, 0.0, LINK3_LENGTH)

#: Rated joint torques of the PUMA 560 [N m] (Armstrong, Khatib & Burdick 1986, Table 7), used as effort limits.
EFFORT_LIMITS: tuple[float, float, float] = (97.6, 186.4, 89.4)

#: Joint velocity limits written to the URDF [rad/s]; informative only (the plant does not clip velocities).
VELOCITY_LIMITS: tuple[float, float, float] = (8.0, 8.0, 10.0)

#: Joint position limits [rad]: the PUMA 560's spans (320, 270, 270 deg, Corke's toolbox), centred on this
#: model's zero for joints 1-2 and on the stretched elbow (q3 = 90 deg) for joint 3.
POSITION_LIMITS: tuple[tuple[float, float], ...] = (
    (math.radians(-160.0), math.radians(160.0)),
    (math.radians(-135.0), math.radians(135.0)),
    (math.radians(-45.0), math.radians(225.0)),
)

#: Radii [m] that turn a joint error into a distance in the paper's Table 1: links 2 and 3 are "each 0.5 meter
#: long"; the printed mm column equals deg * (1.0, 1.0, 0.5) m, which is what we use.
TABLE1_RADII: tuple[float, float, float] = (1.0, 1.0, 0.5)

#: Paper's motion: start and goal joint angles [deg] and duration [s].
Q_START_DEG: tuple[float, float, float] = (0.0, 45.0, 45.0)
Q_GOAL_DEG: tuple[float, float, float] = (90.0, -45.0, 135.0)
MOTION_DURATION: float = 1.0

#: Paper's 10% inertia error: default sign pattern (link 1 +10%, link 2 -10%, link 3 +10%). The paper says only
#: "+-10% error about its measured inertial values"; the pattern is our choice and a parameter.
INERTIA_SCALE: tuple[float, float, float] = (1.1, 0.9, 1.1)

#: The paper's "maximum load (~2.3 kg)" and half of it [kg].
MAX_LOAD: float = 2.3
HALF_LOAD: float = 1.15
