"""The numbers the paper prints, in one place: Table 1 and the settings of Section 3.

Source
------
Lee, C.S.G. & Chung, M.J., *An Adaptive Control Strategy for Computer-Based Manipulators*, RDS-TR-10-82,
University of Michigan, 1982: Section 3 (settings) and Table 1 "Comparison of Controllers".

Reading of the scanned table
----------------------------
The scan (``/work/shared/000_369b42e39313f322.txt``) lost some of Table 1's alignment: its adaptive columns come in
the order *mm, degrees, final error* (the PD columns in the order degrees, mm, final error), and the no-load
adaptive row holds a single triple, ``2.51 1.41 0.67``. We read that triple as the adaptive *max error in mm*:

- it sits in the first adaptive column, which is the mm column in the two complete rows;
- as a max error it is below the PD's no-load max errors (3.24 5.64 4.55 mm), as the text says of every load;
- its degree equivalents would be 2.51/17.45 = 0.144, 1.41/17.45 = 0.081 and 0.67/8.73 = 0.077 deg (radii
  1, 1, 0.5 m, the relation every complete row obeys); we do **not** store them, since they are not printed.

The no-load adaptive degrees and final errors are missing (``None``).
"""

from __future__ import annotations

CITATION = (
    "Lee, C.S.G. & Chung, M.J., An Adaptive Control Strategy for Computer-Based Manipulators, RDS-TR-10-82, "
    "University of Michigan, 1982, Section 3 and Table 1 'Comparison of Controllers'"
)

#: Payloads of Table 1 [kg]: no load, half of the maximum load, the maximum load ("~2.3 Kg").
PAYLOADS: tuple[float, float, float] = (0.0, 1.15, 2.3)

#: Table 1 as printed, per (controller, payload [kg]): per-joint max tracking error [deg] and [mm], final
#: position error [mm]. ``None`` where the scan lost the value.
TABLE1: dict[tuple[str, float], dict[str, tuple[float, float, float] | None]] = {
    ("pd", 0.0): {
        "max_error_deg": (0.1858, 0.3234, 0.5214),
        "max_error_mm": (3.24, 5.64, 4.55),
        "final_error_mm": (1.59, 0.45, 0.49),
    },
    ("pd", 1.15): {
        "max_error_deg": (0.2286, 0.4351, 0.7774),
        "max_error_mm": (3.99, 7.59, 6.78),
        "final_error_mm": (2.17, 0.24, 1.75),
    },
    ("pd", 2.3): {
        "max_error_deg": (0.2719, 0.5042, 0.9008),
        "max_error_mm": (4.75, 8.80, 7.86),
        "final_error_mm": (2.49, 1.02, 2.69),
    },
    ("adaptive", 0.0): {
        "max_error_deg": None,  # lost in the scan
        "max_error_mm": (2.51, 1.41, 0.67),  # the only surviving triple, read as the mm column (see above)
        "final_error_mm": None,  # lost in the scan
    },
    ("adaptive", 1.15): {
        "max_error_deg": (0.0460, 0.2818, 0.1076),
        "max_error_mm": (0.80, 4.92, 0.94),
        "final_error_mm": (0.12, 4.64, 0.31),
    },
    ("adaptive", 2.3): {
        "max_error_deg": (0.0771, 0.3988, 0.0663),
        "max_error_mm": (1.35, 6.96, 0.58),
        "final_error_mm": (0.75, 6.32, 0.07),
    },
}

#: Notes on the printed table, repeated in table1.json and the report.
NOTES: tuple[str, ...] = (
    "The scan lists the adaptive columns in the order mm, degrees, final error.",
    "The no-load adaptive row is incomplete: only '2.51 1.41 0.67' survives; we read it as the max error in mm "
    "(first adaptive column, below the PD's no-load mm as the text says of every load); its degrees and final "
    "errors are missing (null).",
    "mm = deg x (pi/180) x (1.0, 1.0, 0.5) m in every complete row: the paper's 'link 2 and link 3 are each 0.5 "
    "meter long' turns joint 1 and 2 errors into mm at 1 m and joint 3 errors at 0.5 m.",
    "The paper gives neither the sampling period T, nor where the payload sits, nor the sign pattern of the "
    "+-10% inertia error, nor the units of the perturbation state; peak torques and saturation are not printed.",
)

#: Settings printed in Section 3.
Q_DIAG = 0.1  # diag Q = 0.1 (6)
R_DIAG = 1e-6  # diag R = 1e-6 (3)
P0_DIAG = 1500.0  # diag P(0) = 1500 (9 x 9)
FORGETTING = 0.95  # r of Eqs. (14)-(15)
A0_DIAG = 0.5  # diag A(0) = 0.5; B(0) = [0; I]
KP, KV = 100.0, 20.0  # PD gains


def paper_rows() -> list[dict]:
    """Table 1 as rows shaped like ours (``table1.json``'s ``paper`` block); unprinted fields are ``None``."""
    rows = []
    for (controller, payload), vals in TABLE1.items():
        rows.append(
            {
                "controller": controller,
                "units": None,  # the paper does not say
                "payload_kg": payload,
                "period_s": None,  # the paper does not give T
                "max_error_deg": _list(vals["max_error_deg"]),
                "max_error_mm": _list(vals["max_error_mm"]),
                "final_error_mm": _list(vals["final_error_mm"]),
                "peak_torque_nm": None,  # shown only as Figs. 12-14
                "saturated_steps": None,
                "diverged": False,
            }
        )
    return rows


def paper_value(controller: str, payload: float, key: str) -> list[float] | None:
    """One printed triple (``None`` when it is not printed or the cell does not exist)."""
    base = "adaptive" if controller.startswith("adaptive") and controller != "adaptive-residual" else controller
    vals = TABLE1.get((base, float(payload)))
    return None if vals is None else _list(vals.get(key))


def _list(x) -> list[float] | None:
    return None if x is None else [float(v) for v in x]
