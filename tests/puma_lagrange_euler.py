"""Independent oracle: the closed-form Lagrange-Euler model of Lee & Chung's (1982) 3-joint PUMA, Section 3.

Written from the paper, not from Pinocchio (nothing here imports it). The paper expands the L-E equations

    tau_i = sum_j D_ij qdd_j + sum_jk H_ijk qd_j qd_k + G_i,

H_ijk = H_ikj, i.e. ``H_i11 qd1^2 + 2 H_i12 qd1 qd2 + ...`` (the factor 2 on cross terms), into named coefficients
built from the pseudo-inertia matrices J_i of the links (4x4, in DH frame i), d_2 and a_2. The coefficients below
keep the paper's names and its term order, so they read next to the printed page; where the print is wrong the
corrected term is used and the printed one is quoted in a ``# printed:`` comment (the full list, with the evidence,
is in the README). :func:`printed_mass_matrix` keeps the printed D as printed, to document its typo.

The corrections were found by deriving the L-E model of this DH arm symbolically (sympy, with a general symmetric
J_i: ``D_ik = sum_j Tr(U_jk J_j U_ji^T)``, ``H_ikm = sum_j Tr(U_jkm J_j U_ji^T)``,
``G_i = -sum_j m_j g^T U_ji s_j``) and comparing it with each printed coefficient term by term.

Scope: the printed coefficients omit every term whose J entry vanishes for the paper's arm (products of inertia
neglected, COM of link 2 in its x-z plane, COM of link 3 on its z axis); :class:`PumaLE` refuses parameters for which
one of those entries is non-zero, so the oracle never silently drops a term. Inertia scaling and a point payload on
z_3 keep that structure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pinadapt import puma_params as P  # noqa: N812

#: J entries (link, row, col; 1-based as in the paper) the printed coefficients assume to be zero.
_DROPPED = ((2, 1, 2), (2, 2, 3), (2, 2, 4), (3, 1, 2), (3, 1, 3), (3, 1, 4), (3, 2, 3), (3, 2, 4))


def pseudo_inertia(mass: float, inertia: Sequence[float], com: Sequence[float]) -> np.ndarray:
    """The paper's J_i (4x4): principal COM inertia (Ixx, Iyy, Izz) in DH frame i axes, COM s_i = (x, y, z).

    ``J_i = [[(-Ixx+Iyy+Izz)/2 + m x^2, m x y, m x z, m x], [., (Ixx-Iyy+Izz)/2 + m y^2, m y z, m y],
    [., ., (Ixx+Iyy-Izz)/2 + m z^2, m z], [m x, m y, m z, m]]`` (products of inertia neglected, as in the paper).
    """
    Ixx, Iyy, Izz = (float(v) for v in inertia)
    x, y, z = (float(v) for v in com)
    m = float(mass)
    return np.array(
        [
            [(-Ixx + Iyy + Izz) / 2 + m * x * x, m * x * y, m * x * z, m * x],
            [m * x * y, (Ixx - Iyy + Izz) / 2 + m * y * y, m * y * z, m * y],
            [m * x * z, m * y * z, (Ixx + Iyy - Izz) / 2 + m * z * z, m * z],
            [m * x, m * y, m * z, m],
        ]
    )


def point_mass_pseudo_inertia(mass: float, position: Sequence[float]) -> np.ndarray:
    """``m r r^T`` with ``r = (x, y, z, 1)``: what a point mass at ``position`` (in DH frame i) adds to J_i."""
    r = np.array([*(float(v) for v in position), 1.0])
    return float(mass) * np.outer(r, r)


@dataclass(frozen=True)
class PumaLE:
    """The paper's L-E model for given pseudo-inertias; build it with :meth:`from_params`.

    Attributes
    ----------
    J : (3, 4, 4) array
        J_1, J_2, J_3 (``J[i-1][r-1, c-1]`` is the paper's J_irc).
    d2, a2 : float
        [m], the paper's d_2 and a_2.
    g : float
        [m/s^2], acting along -z_0.
    """

    J: np.ndarray
    d2: float
    a2: float
    g: float

    def __post_init__(self):
        J = np.asarray(self.J, dtype=float)
        if J.shape != (3, 4, 4) or not np.allclose(J, np.swapaxes(J, 1, 2), rtol=0, atol=0):
            raise ValueError("J must be three symmetric 4x4 pseudo-inertia matrices")
        for i, r, c in _DROPPED:
            if J[i - 1, r - 1, c - 1] != 0.0:
                raise ValueError(
                    f"J_{i}{r}{c} = {J[i - 1, r - 1, c - 1]:g} != 0: the paper's coefficients drop its terms"
                )
        object.__setattr__(self, "J", J)

    @classmethod
    def from_params(
        cls,
        inertia_scale: Sequence[float] = (1.0, 1.0, 1.0),
        payload: float = 0.0,
        payload_z: float = P.TOOL_OFFSET[2],
    ) -> PumaLE:
        """The arm of :mod:`pinadapt.puma_params`, with each COM inertia scaled and a point payload.

        Parameters
        ----------
        inertia_scale : factor on link i's inertia about its COM (masses and COMs exact).
        payload : point mass [kg] on link 3's z axis, at (0, 0, payload_z) in DH frame 3 (default: the tool).
        """
        J = []
        for i in range(3):
            Ii = [inertia_scale[i] * v for v in P.INERTIAS[i]]
            J.append(pseudo_inertia(P.MASSES[i], Ii, P.COMS[i]))
        J[2] = J[2] + point_mass_pseudo_inertia(payload, (0.0, 0.0, payload_z))
        return cls(np.array(J), d2=P.DH[1][0], a2=P.DH[1][1], g=P.GRAVITY)

    def j(self, i: int, r: int, c: int) -> float:
        """The paper's J_irc (1-based)."""
        return float(self.J[i - 1, r - 1, c - 1])

    def gvec(self, i: int, k: int) -> float:
        """The paper's g_ik = g * (m_i x_i, m_i y_i, m_i z_i, m_i)[k-1] = g J_ik4."""
        # printed: "[g_11 g_12 g_13]^T = [m_i g x_i  m_i g y_i  m_i g z_i]^T"; G_2 also uses g_24, g_34 = m_i g
        return self.g * self.j(i, k, 4)

    # ------------------------------------------------------------------ the paper's coefficients
    def coefficients(self, q: Sequence[float]) -> dict[str, float]:
        """Every named coefficient of Section 3 at q (rad): D11..D33, H111..H333 (all 27), G1..G3."""
        j, d2, a2 = self.j, self.d2, self.a2
        _, q2, q3 = (float(v) for v in q)
        S2, C2, S3, C3 = math.sin(q2), math.cos(q2), math.sin(q3), math.cos(q3)
        c: dict[str, float] = {}

        # (1) D(q)
        c["D11"] = (
            j(1, 1, 1)
            + j(1, 3, 3)
            + j(2, 1, 1) * C2**2
            + 2 * j(2, 1, 4) * a2 * C2**2
            + j(2, 2, 2) * S2**2
            + j(2, 3, 3)
            + 2 * j(2, 3, 4) * d2
            + j(2, 4, 4) * (a2**2 * C2**2 + d2**2)
            + j(3, 1, 1) * (S3**2 * S2**2 - 2 * S3 * C3 * S2 * C2 + C3**2 * C2**2)
            + j(3, 2, 2)
            # printed: "2 s_3 C_3 S_2 C_2" (lower-case s_3)
            + j(3, 3, 3) * (S3**2 * C2**2 + 2 * S3 * C3 * S2 * C2 + C3**2 * S2**2)
            + j(3, 4, 4) * (a2**2 * C2**2 + d2**2)
            + 2 * j(3, 3, 4) * (a2 * S3 * C2**2 + a2 * C3 * S2 * C2)
        )
        c["D22"] = (
            j(2, 1, 1)
            + j(2, 2, 2)
            + 2 * j(2, 1, 4) * a2
            + j(2, 4, 4) * a2**2
            + j(3, 1, 1)
            + j(3, 3, 3)
            + j(3, 4, 4) * a2**2
            + 2 * j(3, 3, 4) * a2 * S3
        )
        c["D33"] = j(3, 1, 1) + j(3, 3, 3)  # printed: "J_331 + J_333"
        c["D12"] = c["D21"] = (
            j(2, 1, 3) * S2
            + j(2, 1, 4) * d2 * S2
            + j(2, 3, 4) * a2 * S2
            + j(2, 4, 4) * a2 * d2 * S2
            + j(3, 4, 4) * a2 * d2 * S2
            + j(3, 3, 4) * d2 * (S3 * S2 - C3 * C2)
        )
        c["D13"] = c["D31"] = j(3, 3, 4) * d2 * (S3 * S2 - C3 * C2)
        c["D23"] = c["D32"] = j(3, 1, 1) + j(3, 3, 3) + j(3, 3, 4) * a2 * S3

        # (2) H: H_ijk, symmetric in (j, k)
        # printed in H211 and H311: "... - C_3^3 S_2 C_2" (cube); the bracket is -S_23 C_23, so C_3^2
        b = S3**2 * S2 * C2 + S3 * C3 * S2**2 - S3 * C3 * C2**2 - C3**2 * S2 * C2
        c["H111"] = 0.0
        c["H122"] = (
            j(2, 1, 3) * C2
            + j(2, 1, 4) * d2 * C2
            + j(2, 3, 4) * a2 * C2
            + j(2, 4, 4) * a2 * d2 * C2
            + j(3, 4, 4) * a2 * d2 * C2
            + j(3, 3, 4) * d2 * (S3 * C2 + C3 * S2)
        )
        c["H133"] = j(3, 3, 4) * d2 * (S3 * C2 + C3 * S2)
        c["H211"] = (
            j(2, 1, 1) * S2 * C2
            - j(2, 2, 2) * S2 * C2
            + 2 * j(2, 1, 4) * a2 * S2 * C2
            + j(2, 4, 4) * a2**2 * S2 * C2
            + (j(3, 3, 3) - j(3, 1, 1)) * b
            + j(3, 4, 4) * a2**2 * S2 * C2
            + j(3, 3, 4) * (2 * a2 * S3 * S2 * C2 + a2 * C3 * S2**2 - a2 * C3 * C2**2)
        )
        c["H222"] = 0.0
        c["H233"] = j(3, 3, 4) * a2 * C3
        c["H311"] = (j(3, 3, 3) - j(3, 1, 1)) * b + j(3, 3, 4) * (a2 * S3 * S2 * C2 - a2 * C3 * C2**2)
        c["H322"] = -j(3, 3, 4) * a2 * C3
        c["H333"] = 0.0
        c["H112"] = -c["H211"]
        c["H113"] = -c["H311"]
        c["H123"] = c["H133"]
        c["H212"] = 0.0
        c["H213"] = 0.0
        c["H223"] = -c["H322"]
        c["H312"] = 0.0
        c["H313"] = 0.0
        c["H323"] = 0.0
        for i in (1, 2, 3):
            for k in (1, 2, 3):
                for m in range(1, k):
                    c[f"H{i}{k}{m}"] = c[f"H{i}{m}{k}"]

        # (3) G(q)
        g = self.gvec
        c["G1"] = 0.0
        c["G2"] = -(a2 * g(3, 4) * C2 + a2 * g(2, 4) * C2 + S3 * g(3, 3) * C2 + C3 * g(3, 3) * S2 + C2 * g(2, 1))
        c["G3"] = -g(3, 3) * (S3 * C2 + C3 * S2)
        return c

    # ------------------------------------------------------------------ assembled
    def mass_matrix(self, q: Sequence[float]) -> np.ndarray:
        """D(q) (3x3)."""
        c = self.coefficients(q)
        return np.array([[c[f"D{i}{k}"] for k in (1, 2, 3)] for i in (1, 2, 3)])

    def h_tensor(self, q: Sequence[float]) -> np.ndarray:
        """H_ijk as a (3, 3, 3) array (``[i-1, j-1, k-1]``)."""
        c = self.coefficients(q)
        return np.array([[[c[f"H{i}{j}{k}"] for k in (1, 2, 3)] for j in (1, 2, 3)] for i in (1, 2, 3)])

    def velocity_terms(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """The vector H(q, qd): ``H_i = sum_jk H_ijk qd_j qd_k`` (Coriolis and centrifugal torques) [N m]."""
        qd = np.asarray(qd, dtype=float)
        return np.einsum("ijk,j,k->i", self.h_tensor(q), qd, qd)

    def gravity(self, q: Sequence[float]) -> np.ndarray:
        """G(q) [N m]."""
        c = self.coefficients(q)
        return np.array([c["G1"], c["G2"], c["G3"]])

    def torque(self, q, qd, qdd) -> np.ndarray:
        """tau = D qdd + H + G [N m]."""
        return self.mass_matrix(q) @ np.asarray(qdd, dtype=float) + self.velocity_terms(q, qd) + self.gravity(q)

    def acceleration(self, q, qd, tau) -> np.ndarray:
        """The state equation: qdd = D^-1 (beta + tau) with beta = -(H + G).

        printed: beta_i = +(H_i + G_i), i.e. ``qdd = alpha [H + G] + tau``; the sign of beta is lost.
        """
        beta = -(self.velocity_terms(q, qd) + self.gravity(q))
        return np.linalg.solve(self.mass_matrix(q), beta + np.asarray(tau, dtype=float))

    # ------------------------------------------------------------------ the print, as printed
    def printed_mass_matrix(self, q: Sequence[float]) -> np.ndarray:
        """D(q) exactly as printed: D33 = "J_331 + J_333", J_331 read as the symmetric entry J_313 (= m x z).

        For this arm J_313 = 0, so the printed D33 is J_333 alone, smaller than D23 near q3 = 90 deg: the printed
        D is then not positive definite.
        """
        D = self.mass_matrix(q)
        D[2, 2] = self.j(3, 1, 3) + self.j(3, 3, 3)
        return D

    def printed_h211(self, q: Sequence[float]) -> float:
        """H211 exactly as printed, with "C_3^3" in the (J_333 - J_311) bracket (H311 has the same bracket)."""
        _, q2, q3 = (float(v) for v in q)
        S2, C2, C3 = math.sin(q2), math.cos(q2), math.cos(q3)
        # printed bracket minus corrected bracket: -(C_3^3 - C_3^2) S_2 C_2
        delta = -(C3**3 - C3**2) * S2 * C2
        return self.coefficients(q)["H211"] + (self.j(3, 3, 3) - self.j(3, 1, 1)) * delta
