"""Bad input everywhere a user types: every CLI subcommand and option, every public constructor.

Two tables. ``CLI_CASES``: (argv, fragments); the command must exit with status 2 and write exactly one line to
stderr that contains every fragment (valid choices are listed for unknown names), never a traceback.
``API_CASES``: (call, exception class, fragments); the call must raise the package's own exception.

``test_every_option_has_a_row`` keeps ``CLI_CASES`` complete: every subcommand that ``pinadapt --help`` lists and
every option of it that takes a value must appear in some row (a new command or option fails it until a row is
added here).

Unreadable URDF: the tests run as root in CI, where ``chmod 000`` does not stop a read; the unreadable cases are a
directory named ``*.urdf`` and a file of non-UTF-8 bytes. ``test_unreadable_by_permission`` runs only as non-root.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pinadapt import exceptions as exc
from pinadapt.bench import chain_urdf
from pinadapt.cli import build_parser, main

# --------------------------------------------------------------------------------------------- input files
GOOD_LINK = (
    '<link name="{name}"><inertial><mass value="1"/>'
    '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>{visual}</link>'
)
JOINT = (
    '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
    '<limit lower="-3" upper="3" effort="100" velocity="10"/></joint>'
)


def one_joint_urdf(mesh: str | None = None, mass: float = 1.0) -> str:
    """A valid one-joint URDF; ``mesh``: a <mesh filename> on the moving link; ``mass`` of that link [kg]."""
    visual = f'<visual><geometry><mesh filename="{mesh}"/></geometry></visual>' if mesh else ""
    link = GOOD_LINK.format(name="l1", visual=visual).replace('mass value="1"', f'mass value="{mass:g}"')
    return f'<?xml version="1.0"?>\n<robot name="one"><link name="base"/>{JOINT}{link}</robot>\n'


def billion_laughs() -> str:
    """The classic entity bomb: 10 levels of 10 references, 10^9 'lol's if expanded."""
    ents = ['<!ENTITY lol "lol">'] + [
        f'<!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">' for i in range(1, 10)
    ]
    return '<?xml version="1.0"?>\n<!DOCTYPE robot [\n' + "\n".join(ents) + "\n]>\n<robot name='x'>&lol9;</robot>\n"


def two_joint_urdf(mimic: bool = False) -> str:
    """A two-joint chain; ``mimic``: the second joint follows the first (and nothing is left to control)."""
    j2 = (
        JOINT.replace('"j1"', '"j2"')
        .replace('link="base"', 'link="l1"')
        .replace('link="l1"/><axis', 'link="l2"/><axis')
    )
    if mimic:
        j2 = j2.replace("</joint>", '<mimic joint="j1"/></joint>')
    links = GOOD_LINK.format(name="l1", visual="") + GOOD_LINK.format(name="l2", visual="")
    return f'<robot name="two"><link name="base"/>{JOINT}{j2}{links}</robot>\n'


#: URDFs that urdfdom would refuse with several lines on fd 2, or Pinocchio accept without a word: (file name,
#: text, fragments of pinadapt's one line). Each is also run in a real process by ``test_bad_urdf_fd2_is_one_line``.
def _bad_urdfs() -> list[tuple[str, str, tuple[str, ...]]]:
    good = one_joint_urdf()

    def sub(old: str, new: str) -> str:
        assert old in good, old
        return good.replace(old, new, 1)

    return [
        ("zero_axis.urdf", sub('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'), ("joint 'j1' has a zero axis",)),
        ("nan_axis.urdf", sub('<axis xyz="0 0 1"/>', '<axis xyz="0 nan 1"/>'), ("<axis> xyz='0 nan 1'", "finite")),
        (
            "triangle.urdf",
            sub('izz="0.01"', 'izz="0.05"'),
            ("link 'l1'", "violates the triangle inequality", "0.01 + 0.01 < 0.05"),
        ),
        ("negative_inertia.urdf", sub('ixx="0.01"', 'ixx="-0.01"'), ("link 'l1'", "not positive semi-definite")),
        ("nan_inertia.urdf", sub('ixx="0.01"', 'ixx="nan"'), ("link 'l1' <inertia> ixx='nan'", "finite")),
        ("nan_mass.urdf", sub('<mass value="1"/>', '<mass value="nan"/>'), ("link 'l1' <mass> value='nan'",)),
        ("inf_mass.urdf", sub('<mass value="1"/>', '<mass value="inf"/>'), ("<mass> value='inf'", "finite")),
        (
            "nan_origin.urdf",
            sub('<axis xyz="0 0 1"/>', '<origin xyz="0 0 nan"/><axis xyz="0 0 1"/>'),
            ("joint 'j1' <origin> xyz='0 0 nan'",),
        ),
        ("floating.urdf", sub('type="revolute"', 'type="floating"'), ("joint 'j1' is floating", "fixed-base")),
        ("planar.urdf", sub('type="revolute"', 'type="planar"'), ("joint 'j1' is planar", "unactuated base")),
        ("hinge.urdf", sub('type="revolute"', 'type="hinge"'), ("type 'hinge'", "valid types:", "continuous")),
        ("effort0.urdf", sub('effort="100"', 'effort="0"'), ("effort='0'", "no torque at all", "(> 0)")),
        ("effortnan.urdf", sub('effort="100"', 'effort="nan"'), ("<limit> effort='nan'", "finite")),
        (
            "nolimit.urdf",
            sub('<limit lower="-3" upper="3" effort="100" velocity="10"/>', ""),
            ("joint 'j1' (revolute) has no <limit>",),
        ),
        ("duplicate_link.urdf", sub('<link name="base"/>', '<link name="base"/><link name="base"/>'), ("two links",)),
        (
            "two_roots.urdf",
            sub('<link name="base"/>', '<link name="base"/><link name="stray"/>'),
            ("2 links have no parent",),
        ),
        (
            "missing_child.urdf",
            sub('<child link="l1"/>', '<child link="nope"/>'),
            ("child link 'nope' is not defined",),
        ),
        ("empty.urdf", '<robot name="empty"/>', ("has no <link>",)),
        ("noname.urdf", sub('<robot name="one">', "<robot>"), ("<robot> has no name",)),
        (
            "deep.urdf",
            '<robot name="deep">' + "<a>" * 100_000 + "</a>" * 100_000 + "</robot>",
            ("nested more than 64",),
        ),
        ("mimic_all.urdf", two_joint_urdf(mimic=True), ("every moving joint (j1, j2) is coupled by <mimic>",)),
    ]


BAD_URDFS = _bad_urdfs()


def _tamper(good: Path, out: Path, *, meta=None, **arrays) -> None:
    """A copy of the saved run ``good`` with arrays replaced (None removes one) and/or meta_json replaced."""
    import json

    with np.load(good) as z:
        data = {k: z[k] for k in z.files}
    for k, v in arrays.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    if meta is not None:
        m = json.loads(str(data["meta_json"]))
        data["meta_json"] = np.array(json.dumps(meta(m)))
    np.savez_compressed(out, **data)


def _corrupt_deflate(good: Path, out: Path) -> None:
    """``good`` with bytes in the middle of its largest member's deflate stream flipped."""
    import zipfile

    raw = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as z:
        info = max(z.infolist(), key=lambda i: i.compress_size)
    name_len = int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    mid = start + info.compress_size // 2
    raw[mid : mid + 16] = bytes(b ^ 0x5A for b in raw[mid : mid + 16])
    out.write_bytes(bytes(raw))


def _declared_bomb(good: Path, out: Path, size: int = 4 * 2**30 - 2) -> None:
    """``good`` rewritten with a member ``q.npy`` that declares ``size`` bytes uncompressed (as a zip bomb of 4 MB
    does: the reader would be asked for 4 GiB); the sizes are patched, so the file itself stays small."""
    import zipfile

    with zipfile.ZipFile(good) as z:
        members = {i.filename: z.read(i) for i in z.infolist()}
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    raw = bytearray(out.read_bytes())
    name = b"q.npy"
    pos = raw.find(b"PK\x03\x04")
    while pos >= 0:  # local headers: uncompressed size at +22
        if raw[pos + 30 : pos + 30 + len(name)] == name:
            raw[pos + 22 : pos + 26] = size.to_bytes(4, "little")
        pos = raw.find(b"PK\x03\x04", pos + 4)
    pos = raw.find(b"PK\x01\x02")
    while pos >= 0:  # central directory: uncompressed size at +24
        if raw[pos + 46 : pos + 46 + len(name)] == name:
            raw[pos + 24 : pos + 28] = size.to_bytes(4, "little")
        pos = raw.find(b"PK\x01\x02", pos + 4)
    out.write_bytes(bytes(raw))


#: Hostile saved runs for ``pinadapt plot``: (file name, how it is made from a good run, fragments).
def _hostile_runs():
    def settings(value):
        return lambda m: {**m, "settings": value}

    def robot(name):
        return lambda m: {**m, "settings": {**m["settings"], "robot": name, "robot_source": name}}

    return [
        ("corrupt_deflate.npz", _corrupt_deflate, ("not a pinadapt run",)),
        ("meta_extra.npz", lambda g, o: _tamper(g, o, meta=lambda m: {**m, "evil": 1}), ("'evil' is unexpected",)),
        ("meta_list.npz", lambda g, o: _tamper(g, o, meta=lambda m: [1, 2]), ("meta_json is a list",)),
        ("settings_list.npz", lambda g, o: _tamper(g, o, meta=settings([1])), ("'settings' is list",)),
        ("empty_t.npz", lambda g, o: _tamper(g, o, t=np.zeros(0)), ("t has 0 samples",)),
        ("bomb.npz", _declared_bomb, ("uncompressed", "above the memory budget", "PINADAPT_MAX_MEMORY")),
        ("passwd.npz", lambda g, o: _tamper(g, o, meta=robot("/etc/passwd")), ("'/etc/passwd'", "not read it")),
        ("q_1d.npz", lambda g, o: _tamper(g, o, q=np.zeros(11)), ("q has shape (11,)",)),
        ("tau_short.npz", lambda g, o: _tamper(g, o, tau=np.zeros((3, 3))), ("tau has shape (3, 3)", "N = 10")),
        ("q_str.npz", lambda g, o: _tamper(g, o, q_true=np.full((11, 3), "x")), ("q_true has shape", "dtype <U1")),
        ("error_nan.npz", lambda g, o: _tamper(g, o, error=np.full((11, 3), np.nan)), ("error is not finite",)),
        ("no_tau.npz", lambda g, o: _tamper(g, o, tau=None), ("no array 'tau'",)),
        ("diag_bad.npz", lambda g, o: _tamper(g, o, diag__x=np.zeros(3)), ("diagnostic 'x' has shape (3,)",)),
    ]


HOSTILE_RUNS = _hostile_runs()


@pytest.fixture(scope="module")
def d(tmp_path_factory) -> Path:
    """A folder of bad inputs (names used by the tables as ``{d}/...``)."""
    d = tmp_path_factory.mktemp("bad")
    (d / "bad.urdf").write_text("this is not <robot")
    (d / "bin.urdf").write_bytes(b"\xff\xfe\x00\x01 not text \x80\x81")
    (d / "dir.urdf").mkdir()
    (d / "laughs.urdf").write_text(billion_laughs())
    (d / "xacro.urdf").write_text(
        '<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:include filename="$(find p)/a.xacro"/>'
        "</robot>"
    )
    (d / "nomass.urdf").write_text(one_joint_urdf(mass=0.0))
    (d / "escape.urdf").write_text(one_joint_urdf(mesh="../../../../etc/passwd"))
    (d / "absolute.urdf").write_text(one_joint_urdf(mesh="/etc/passwd"))
    (d / "http.urdf").write_text(one_joint_urdf(mesh="http://example.invalid/m.stl"))
    (d / "fixed.urdf").write_text('<robot name="f"><link name="base"/></robot>')
    for name, text, _ in BAD_URDFS:
        (d / name).write_text(text)
    (d / "chain500.urdf").write_text(chain_urdf(500))
    (d / "afile").write_text("a file, not a folder\n")
    (d / "badheader.csv").write_text("t,a,b,c\n0,0,45,45\n1,10,40,50\n")
    (d / "backwards.csv").write_text("t,q1,q2,q3\n0,0,45,45\n1,10,40,50\n0.5,0,45,45\n")
    (d / "w.csv").write_text("t,q1,q2,q3\n0,0,45,45\n1,10,40,50\n")
    (d / "s5ms.csv").write_text("t,q1,q2,q3\n" + "".join(f"{k * 0.005!r},{k * 0.1!r},45,45\n" for k in range(5)))
    (d / "target.json").write_text("{}\n")
    (d / "link.json").symlink_to(d / "target.json")
    import pinadapt

    pinadapt.run(controller="pd", duration=0.01).save(d / "run.npz")  # a good run, for the options of `plot`
    (d / "wchanged.csv").write_text("t,q1,q2,q3\n0,0,45,45\n0.3,5,40,50\n")  # a run from a file, then the file edited
    pinadapt.run(waypoints=str(d / "wchanged.csv"), controller="pd", compare=False).save(d / "wchanged.npz")
    (d / "wchanged.csv").write_text("t,q1,q2,q3\n0,0,45,45\n0.3,6,40,50\n")
    for name, make, _ in HOSTILE_RUNS:
        make(d / "run.npz", d / name)
    ok = 'cases = 2\nduration = 0.02\n[parameters]\nperiod = 0.01\n[[controllers]]\nname = "pd"\n'
    (d / "c_ok.toml").write_text(ok)
    (d / "c_key.toml").write_text("bogus = 1\n" + ok)
    (d / "c_param.toml").write_text(ok.replace("period = 0.01", "period = 0.01\nmass = 1.0"))
    (d / "c_empty.toml").write_text(ok.replace("period = 0.01", "period = 0.01\npayload = { uniform = [2.0, 1.0] }"))
    (d / "c_negmass.toml").write_text(ok.replace("period = 0.01", "period = 0.01\npayload = { choice = [1.0, -1.0] }"))
    (d / "c_ctrl.toml").write_text(ok.replace('name = "pd"', 'name = "nope"'))
    (d / "c_robot.toml").write_text(
        ok.replace("period = 0.01", 'period = 0.01\nrobot = { choice = ["puma3", "nope"] }')
    )
    (d / "c_bad.toml").write_text("cases = = 2\n")
    return d


# --------------------------------------------------------------------------------------------- CLI table
NAN, INF = "nan", "inf"
CLI_CASES: list[tuple[str, tuple[str, ...]]] = [
    # top level
    ("nope", ("invalid choice: 'nope'", "simulate")),
    ("simulate --no-such-option 1", ("unrecognized arguments",)),
    # simulate: names
    ("simulate --robot nope", ("unknown robot 'nope'", "valid choices:", "puma3")),
    ("simulate --controller nope", ("unknown controller 'nope'", "adaptive", "pd")),
    ("simulate --trajectory nope", ("unknown trajectory 'nope'", "paper", "quintic", "trapezoidal")),
    ("simulate --payload 1 --payload-frame nope", ("unknown", "frame 'nope'", "tool")),
    ("simulate --payload-frame nope", ("frame 'nope'", "tool")),
    ("simulate --controller adaptive --units furlongs", ("unknown units 'furlongs'", "deg", "si")),
    ("simulate --controller adaptive --guard nope", ("'nope'", "eig", "none", "trace")),
    ("simulate --controller tvlqr-analytic --discretization nope", ("'nope'", "euler", "zoh")),
    ("simulate --controller pd --units deg", ("--units", "not an option of controller 'pd'", "--Kp")),
    # simulate: URDF files
    ("simulate --urdf {d}/missing.urdf", ("does not exist",)),
    ("simulate --urdf {d}/dir.urdf", ("not a file",)),
    ("simulate --urdf {d}/bin.urdf", ("cannot be read",)),
    ("simulate --urdf {d}/bad.urdf", ("not well-formed XML",)),
    ("simulate --robot {d}/bad.urdf", ("not well-formed XML",)),
    ("simulate --urdf {d}/fixed.urdf", ("no moving joint",)),
    ("simulate --urdf {d}/nomass.urdf", ("no usable mass",)),
    ("simulate --urdf {d}/laughs.urdf", ("DTD/entity",)),
    ("simulate --urdf {d}/xacro.urdf", ("xacro",)),
    ("simulate --urdf {d}/escape.urdf", ("../../../../etc/passwd", "outside the allowed folders")),
    ("simulate --urdf {d}/absolute.urdf", ("/etc/passwd", "outside the allowed folders")),
    ("simulate --urdf {d}/http.urdf", ("http://", "not accepted")),
    ("simulate --urdf {d}/escape.urdf --package-dir {d}/afile", ("package dir", "is not a folder")),
    *[(f"simulate --urdf {{d}}/{name}", frags) for name, _, frags in BAD_URDFS],
    ("simulate --urdf {d}/chain500.urdf", ("500 degrees of freedom", "memory", "PINADAPT_MAX_MEMORY=")),
    # simulate: one's own trajectory
    ("simulate --waypoints {d}/missing.csv", ("missing.csv", "does not exist")),
    ("simulate --waypoints {d}/badheader.csv", ("header must start with t,q1,q2,q3",)),
    ("simulate --waypoints {d}/backwards.csv", ("times must strictly increase",)),
    ("simulate --waypoints {d}/w.csv --trajectory-file {d}/s5ms.csv", ("not both",)),
    ("simulate --waypoints {d}/w.csv --q0 0 0 0", ("q0_deg", "built-in trajectories only")),
    ("simulate --trajectory-file {d}/s5ms.csv --period 0.001", ("every 5 ms", "the plant's period is 1 ms")),
    ("simulate --trajectory-file {d}/afile", ("expected a .csv",)),
    # simulate: adaptive-residual options
    ("simulate --controller adaptive-residual --prior nope", ("unknown prior 'nope'", "none", "payload-mass")),
    ("simulate --controller adaptive-residual --correction nope", ("unknown correction 'nope'", "B", "none")),
    ("simulate --controller pd --prior payload-mass", ("--prior", "not an option of controller 'pd'", "--Kp")),
    ("simulate --controller adaptive-residual --P0-mass 0", ("P0_mass", "(0, inf)")),
    ("simulate --controller adaptive-residual --trace-max -1", ("trace_max", "(0, inf)")),
    ("simulate --controller adaptive-residual --tau-scale 1 2", ("tau_scale", "expected 3 values")),
    ("simulate --controller adaptive-residual --P0 1 2 3", ("P0", "expected 2 values")),
    ("simulate --controller adaptive-residual --prior payload-mass --prior-frame nope", ("frame 'nope'",)),
    (f"simulate --controller adaptive-residual --prior-offset 0 0 {NAN}", ("payload offset", "finite")),
    # simulate: numbers
    ("simulate --period 0", ("--period", "(0, inf)")),
    ("simulate --period -1", ("--period", "(0, inf)")),
    (f"simulate --period {NAN}", ("--period", "finite")),
    (f"simulate --period {INF}", ("--period", "finite")),
    ("simulate --period abc", ("--period", "invalid float value")),
    ("simulate --duration 0", ("--duration", "(0, inf)")),
    ("simulate --duration -2", ("--duration", "(0, inf)")),
    (f"simulate --duration {NAN}", ("--duration", "finite")),
    ("simulate --motion-duration 0", ("--motion-duration", "(0, inf)")),
    (f"simulate --motion-duration {INF}", ("--motion-duration", "finite")),
    ("simulate --payload -1", ("--payload", ">= 0")),
    (f"simulate --payload {NAN}", ("payload", "finite")),
    (f"simulate --payload {INF}", ("payload", "finite")),
    ("simulate --substeps 0", ("substeps", ">= 1")),
    ("simulate --substeps 1.5", ("--substeps", "invalid int value")),
    ("simulate --seed -1", ("seed", ">= 0")),
    ("simulate --quantization 0", ("quantization", "> 0")),
    (f"simulate --quantization {NAN}", ("quantization",)),
    ("simulate --quantization 1e-320", ("quantization", ">= 1e-12 rad", "2^53")),
    ("simulate --noise -1 0", ("noise", ">= 0")),
    (f"simulate --noise {NAN} 0", ("noise", "finite")),
    ("simulate --noise 1", ("--noise", "expected 2 arguments")),
    ("simulate --controller adaptive --forgetting 0", ("forgetting", "(0, 1]")),
    ("simulate --controller adaptive --forgetting 1.5", ("forgetting", "(0, 1]")),
    ("simulate --controller adaptive --forgetting -0.5", ("forgetting", "(0, 1]")),
    (f"simulate --controller adaptive --forgetting {NAN}", ("forgetting", "finite")),
    ("simulate --controller adaptive --Q -1", ("Q", "positive definite")),
    ("simulate --controller adaptive --Q 0", ("Q", "positive definite")),
    ("simulate --controller tvlqr-analytic --Q 0", ("Q", "positive definite")),
    ("simulate --controller onestep-analytic --R -1", ("R", "positive definite")),
    ("simulate --controller adaptive --R=-1e-6", ("R", "positive definite")),
    (f"simulate --controller adaptive --R {NAN}", ("R", "finite")),
    ("simulate --controller adaptive --P0 0", ("P0", "(0, inf)")),
    (f"simulate --controller adaptive --P0 {INF}", ("P0", "finite")),
    ("simulate --controller adaptive --P0 1e308", ("P0", "at most 1e+100", "overflow")),
    ("simulate --Kp -1", ("Kp", "(0, inf)")),
    (f"simulate --Kp {NAN}", ("Kp", "finite")),
    ("simulate --Kv 0", ("Kv", "(0, inf)")),
    # simulate: the literature's peers and delay-aware options
    ("simulate --controller slotine-li --bodies nope", ("unknown bodies 'nope'", "all", "payload")),
    ("simulate --controller slotine-li --Lambda -1", ("Lambda", "> 0")),
    (f"simulate --controller slotine-li --Lambda {INF}", ("Lambda", "finite")),
    ("simulate --controller slotine-li --Kd 0", ("Kd", "> 0")),
    ("simulate --controller slotine-li --gamma -1", ("gamma", ">= 0")),
    (f"simulate --controller slotine-li --gamma {NAN}", ("gamma", "finite")),
    ("simulate --controller dob --cutoff -1", ("cutoff", "> 0")),
    ("simulate --controller dob --Kp -1", ("Kp", "> 0")),
    ("simulate --controller dob --assumed-delay -1", ("delay", ">= 0")),
    ("simulate --controller dob --assumed-delay 1.5", ("--assumed-delay", "invalid int value")),
    ("simulate --controller dob --aligned --assumed-delay 5000 --duration 0.05", ("delay", "longer than the run")),
    ("simulate --controller slotine-li --assumed-delay 50 --duration 0.05", ("delay", "longer than the run")),
    ("simulate --controller pd --aligned", ("--aligned", "not an option of controller 'pd'")),
    ("simulate --controller pd --assumed-delay 1", ("--assumed-delay", "not an option of controller 'pd'")),
    ("simulate --controller pd --estimate-delay", ("--estimate-delay", "not an option of controller 'pd'")),
    ("simulate --controller pd --fixed-delay", ("--fixed-delay", "not an option of controller 'pd'")),
    (
        "simulate --controller adaptive-residual --estimate-delay --fixed-delay",
        ("--fixed-delay", "not allowed with argument --estimate-delay"),
    ),
    # simulate: vector lengths for the robot (3 links)
    ("simulate --inertia-scale 1 1", ("inertia scale", "expected 3 values", "got 2")),
    ("simulate --inertia-scale 1 -1 1", ("inertia scale", "> 0")),
    (f"simulate --inertia-scale {NAN} 1 1", ("inertia scale", "finite")),
    ("simulate --q0 0 0", ("q0", "expected 3 values", "got 2")),
    ("simulate --qf 0 0 0 0", ("qf", "expected 3 values", "got 4")),
    (f"simulate --q0 {NAN} 0 0", ("q0", "finite")),
    ("simulate --q0", ("--q0", "expected at least one argument")),
    # simulate: plant effects (counts for the robot's 3 joints)
    ("simulate --plant nope", ("unknown plant 'nope'", "pinocchio", "mujoco")),
    ("simulate --delay -1", ("--delay", ">= 0")),
    ("simulate --delay 1.5", ("--delay", "invalid int value")),
    ("simulate --viscous 1 1", ("viscous", "expected 3 values", "got 2")),
    ("simulate --viscous 1 -1 1", ("--viscous", ">= 0")),
    (f"simulate --viscous {NAN} 1 1", ("--viscous", "finite")),
    ("simulate --coulomb 1 1 1 1", ("coulomb", "expected 3 values", "got 4")),
    ("simulate --coulomb -1 0 0", ("--coulomb", ">= 0")),
    (f"simulate --coulomb {INF} 0 0", ("--coulomb", "finite")),
    ("simulate --coulomb-velocity 0", ("--coulomb-velocity", "(0, inf)")),
    (f"simulate --coulomb-velocity {NAN}", ("--coulomb-velocity", "finite")),
    ("simulate --armature 0.1", ("armature", "expected 3 values", "got 1")),
    ("simulate --armature 0.1 -0.1 0", ("--armature", ">= 0")),
    (f"simulate --armature {NAN} 0 0", ("--armature", "finite")),
    ("simulate --actuator-lag -0.001", ("--actuator-lag", "[0, inf)")),
    (f"simulate --actuator-lag {NAN}", ("--actuator-lag", "finite")),
    ("simulate --effects nope", ("unknown effects preset 'nope'", "puma560")),
    ("simulate --robot ur5 --effects puma560", ("effects", "preset is for 3 joints", "has 6")),
    ("simulate --plant mujoco --viscous 1 1", ("viscous", "expected 3 values")),
    # simulate: outputs that cannot be written
    ("simulate --json {d}/afile/m.json", ("--json", "is a file, not a folder")),
    ("simulate --save {d}/afile/r.npz", ("--save", "is a file, not a folder")),
    ("simulate --json {d}", ("--json", "is a folder")),
    # simulate: outputs that must not be replaced (only regular files are; `-` is stdout)
    ("simulate --json /dev/stdout", ("--json", "'/dev/stdout' is a symbolic link", "regular files", "give -")),
    ("simulate --save /dev/null", ("--save", "'/dev/null' is a character device", "regular files")),
    ("simulate --json /dev/full", ("--json", "character device")),
    ("simulate --json {d}/link.json", ("--json", "link.json' is a symbolic link")),
    ("simulate --json /sys/x/out.json", ("--json", "folder '/sys' is not writable")),
    ("simulate --json - --save -", ("--json/--save", "only one of them can go to stdout")),
    # simulate: requests above the memory / time budget, refused before the first step
    ("simulate --duration 1e6", ("1e+09 periods", "memory", "budget of 4 GiB", "PINADAPT_MAX_MEMORY=")),
    ("simulate --period 1e-9", ("1e+09 periods of 1e-09 s", "memory", "PINADAPT_MAX_MEMORY=")),
    ("simulate --period 1e-7", ("1e+07 periods", "time budget of 300 s", "PINADAPT_MAX_SECONDS=")),
    ("simulate --substeps 10000000", ("10000000 RK4 substeps", "time budget", "PINADAPT_MAX_SECONDS=")),
    # robots
    ("robots --no-load --bogus", ("unrecognized arguments: --bogus",)),
    # faults
    ("faults --out {d}/afile", ("--out", "is a file, not a folder")),
    ("faults --out {d}/afile/sub", ("--out", "is a file, not a folder")),
    ("faults --duration 0", ("--duration", "(0, inf)")),
    ("faults --no-long --no-faults", ("--no-long/--no-faults", "nothing to run")),
    (f"faults --duration {NAN}", ("--duration", "finite")),
    ("faults --period -1", ("--period", "(0, inf)")),
    (f"faults --period {INF}", ("--period", "finite")),
    ("faults --seed -1", ("seed", ">= 0")),
    ("faults --dwell -1", ("--dwell", "[0, inf)")),
    ("faults --replicas 0", ("--replicas", ">= 1")),
    ("faults --replicas 22", ("--replicas", "at most 21")),
    (f"faults --dwell {NAN}", ("--dwell", "finite")),
    ("faults --dwell 1e7", ("periods", "memory", "PINADAPT_MAX_MEMORY=", "--dwell")),
    ("faults --period 1e-9", ("1e+09 periods", "PINADAPT_MAX_MEMORY=")),
    ("faults --variants nope", ("unknown fault variant 'nope'", "pd", "adaptive-deg")),
    ("faults --scenarios nope", ("unknown fault scenario 'nope'", "pickup", "noise")),
    ("faults --delay -1", ("--delay", ">= 0")),
    ("faults --plant mujoco --no-long", ("--plant", "pick-up scenarios run on the pinocchio plant only")),
    ("faults --long-variants nope", ("unknown long-run variant 'nope'", "adaptive-deg", "onestep-deg")),
    # real-loop
    ("real-loop --out {d}/afile", ("--out", "is a file, not a folder")),
    ("real-loop --payload -1", ("--payload", "[0, inf)")),
    ("real-loop --periods 0.001 0", ("--periods", "(0, inf)")),
    (f"real-loop --periods {NAN}", ("--periods", "finite")),
    ("real-loop --replicas 0", ("--replicas", ">= 1")),
    ("real-loop --lag 0", ("--lag", "(0, inf)")),
    ("real-loop --variants nope", ("unknown real-loop variant 'nope'", "pd", "adaptive-residual")),
    ("real-loop --cases nope", ("unknown real-loop case 'nope'", "none", "delay1", "puma560")),
    ("real-loop --plants nope", ("unknown plant 'nope'", "pinocchio", "mujoco")),
    # paper
    ("paper --out {d}/afile/x", ("--out", "is a file, not a folder")),
    ("paper --jobs 0", ("--jobs", ">= 1")),
    ("paper --jobs abc", ("--jobs", "invalid int value")),
    ("paper --controllers nope", ("'nope'", "pd", "adaptive-deg")),
    # bench
    ("bench --json {d}/afile/b.json", ("--json", "is a file, not a folder")),
    ("bench --figure {d}/afile/b.png", ("--figure", "is a file, not a folder")),
    ("bench --quick --robots nope", ("unknown robot 'nope'", "puma3")),
    ("bench --quick --controllers pd --scaling 0", ("scaling", ">= 1")),
    ("bench --quick --replays 0", ("replays", ">= 1")),
    ("bench --quick --duration 0", ("duration", "(0, inf)")),
    (f"bench --quick --duration {NAN}", ("duration", "finite")),
    ("bench --quick --threads 0", ("threads", ">= 1")),
    ("bench --quick --campaign-rounds 0", ("campaign rounds", ">= 1")),
    ("bench --quick --controllers", ("--controllers", "expected at least one argument")),
    # arms
    ("arms --arms nope", ("unknown robot 'nope'", "puma3")),
    ("arms --arms {d}/bad.urdf", ("not well-formed XML",)),
    ("arms --controllers nope", ("'nope'", "pd", "adaptive-deg")),
    ("arms --load-fraction -1", ("load fraction", "[0, inf)")),
    ("arms --replicas 0", ("--replicas", ">= 1")),
    (f"arms --load-fraction {NAN}", ("load fraction", "finite")),
    (f"arms --inertia-error {NAN}", ("inertia error", "finite")),
    ("arms --inertia-error 1", ("inertia error", "[0, 1)")),
    ("arms --period 0", ("--period", "(0, inf)")),
    (f"arms --period {INF}", ("--period", "finite")),
    ("arms --motion-duration 0", ("--motion-duration", "(0, inf)")),
    ("arms --duration -1", ("--duration", "(0, inf)")),
    ("arms --viscous -1", ("--viscous", ">= 0")),
    ("arms --effects nope", ("unknown effects preset 'nope'", "puma560")),
    ("arms --json {d}/afile/a.json", ("--json", "is a file, not a folder")),
    ("arms --update {d}/afile/a.md", ("--update", "is a file, not a folder")),
    ("arms --update {d}/missing.md", ("--update", "cannot be read")),
    # view (with --html or --seconds, so that a case that slipped through cannot serve forever)
    ("view --speed 0 --html {d}/v.html", ("--speed", "(0, inf)")),
    (f"view --speed {NAN} --html {{d}}/v.html", ("--speed", "finite")),
    ("view --port 0 --seconds 1", ("port", "[1, 65535]")),
    ("view --port 70000 --seconds 1", ("port", "[1, 65535]")),
    ("view --port abc", ("--port", "invalid int value")),
    ("view --seconds 0", ("--seconds", "(0, inf)")),
    (f"view --seconds {NAN}", ("--seconds", "finite")),
    ("view --run {d}/missing.npz --html {d}/v.html", ("missing.npz", "not a pinadapt run")),
    ("view --run {d}/afile --html {d}/v.html", ("afile", "not a pinadapt run")),
    ("view --run {d}/passwd.npz --html {d}/v.html", ("'/etc/passwd'", "not read it")),
    ("view --html {d}/afile/v.html", ("--html", "is a file, not a folder")),
    ("view --html {d}", ("--html", "is a folder")),
    (f"view --period {NAN} --html {{d}}/v.html", ("--period", "finite")),
    ("view --controller nope --html {d}/v.html", ("unknown controller 'nope'", "pd")),
    ("view --inertia-scale 1 1 --html {d}/v.html", ("inertia scale", "expected 3 values")),
    ("view --delay -2 --html {d}/v.html", ("--delay", ">= 0")),
    ("view --urdf {d}/escape.urdf --html {d}/v.html", ("outside the allowed folders",)),
    ("view --urdf {d}/laughs.urdf --html {d}/v.html", ("DTD/entity",)),
    # campaign (every refusal before any simulation)
    ("campaign {d}/missing.toml --out {d}/co", ("missing.toml", "does not exist")),
    ("campaign {d}/c_bad.toml --out {d}/co", ("c_bad.toml", "not valid TOML")),
    ("campaign {d}/c_key.toml --out {d}/co", ("unknown key 'bogus'", "valid keys", "parameters")),
    ("campaign {d}/c_param.toml --out {d}/co", ("parameters.mass", "unknown parameter", "payload")),
    ("campaign {d}/c_empty.toml --out {d}/co", ("parameters.payload", "empty range")),
    ("campaign {d}/c_negmass.toml --out {d}/co", ("parameters.payload", "negative mass", ">= 0")),
    ("campaign {d}/c_ctrl.toml --out {d}/co", ("unknown controller 'nope'", "adaptive", "pd")),
    ("campaign {d}/c_robot.toml --out {d}/co", ("unknown robot 'nope'", "puma3")),
    ("campaign {d}/c_ok.toml", ("required", "--out")),
    ("campaign {d}/c_ok.toml --out {d}/afile", ("--out", "is a file, not a folder")),
    ("campaign {d}/c_ok.toml --out {d}/co --cases 0", ("--cases", ">= 1")),
    ("campaign {d}/c_ok.toml --out {d}/co --workers 0", ("--workers", ">= 1")),
    ("campaign {d}/c_ok.toml --out {d}/co --scheduler nope", ("--scheduler", "'local' or tcp://HOST:PORT")),
    ("campaign {d}/c_ok.toml --out {d}/co --scheduler-timeout 0", ("--scheduler-timeout", "> 0")),
    (
        "campaign {d}/c_ok.toml --out {d}/co --scheduler tcp://127.0.0.1:9 --scheduler-timeout 1",
        ("tcp://127.0.0.1:9", "no Dask scheduler answered within 1 s"),
    ),
    # plot
    ("plot", ("required: run",)),
    ("plot {d}/missing.npz", ("missing.npz", "is not a file")),
    ("plot {d}/dir.urdf", ("is not a file",)),
    ("plot {d}/afile", ("not a pinadapt run",)),
    ("plot {d}/run.npz --out {d}/afile/sub", ("--out", "is a file, not a folder")),
    ("plot {d}/missing.npz --prefix p", ("is not a file",)),
    *[(f"plot {{d}}/{name}", frags) for name, _, frags in HOSTILE_RUNS],
    ("plot {d}/wchanged.npz", ("trajectory_sha256", "wchanged.csv has changed since the run was recorded", "sha256")),
]

#: Option groups that every simulation command shares (cli/_common.add_run_options): the rows of ``simulate``
#: cover them for the other commands (``view``, ...), which get a few rows of their own above.
SHARED_GROUPS = ("run", "plant", "controller options")

#: Rows whose command validates only after it has started (a progress line before the error): known gaps, each
#: marked xfail(strict) with its reason, so that the fix shows. (None at the moment.)
LATE_VALIDATION: dict[str, str] = {}


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _case_params():
    commands = set(_commands())
    for argv, frags in CLI_CASES:
        cmd = argv.split()[0]
        marks = []
        if cmd not in commands and cmd != "nope":
            marks.append(pytest.mark.skip(reason=f"`pinadapt {cmd}` does not exist in this tree"))
        if argv in LATE_VALIDATION:
            marks.append(pytest.mark.xfail(reason=LATE_VALIDATION[argv], strict=True))
        yield pytest.param(argv, frags, id=argv, marks=marks)


@pytest.mark.parametrize(("argv", "fragments"), list(_case_params()))
def test_cli_refuses_bad_input(argv, fragments, d, capsys):
    args = argv.format(d=d).split()
    try:
        rc = main(args)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err[-2000:])
    assert len(lines) == 1, err  # one line, nothing before it (no progress, no usage block)
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert lines[0].startswith("pinadapt"), lines[0]


def _value_options(p) -> list[str]:
    """Options of a parser (or an argument group) that take a value (flags, --help and --version excluded)."""
    out = []
    for a in p._group_actions if isinstance(p, argparse._ArgumentGroup) else p._actions:
        if not a.option_strings or a.nargs == 0 or isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            continue
        out.append(max(a.option_strings, key=len))
    return out


def test_mujoco_plant_without_the_extra(monkeypatch, capsys):
    """Without the ``mujoco`` package, ``--plant mujoco`` says in one line how to install it."""
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco then raises ImportError
    assert main(["simulate", "--plant", "mujoco"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "pip install 'pinadapt[mujoco]'" in lines[0], lines


def test_every_option_has_a_row():
    covered: dict[str, set[str]] = {}
    for argv, _ in CLI_CASES:
        words = argv.split()
        covered.setdefault(words[0], set()).update(w for w in words[1:] if w.startswith("--"))
    commands = _commands()
    shared = {o for g in commands["simulate"]._action_groups if g.title in SHARED_GROUPS for o in _value_options(g)}
    missing = []
    for name, p in commands.items():
        if name not in covered:
            missing.append(f"pinadapt {name} (no row at all)")
            continue
        ok = covered[name] | (shared & covered["simulate"] if name != "simulate" else set())
        missing += [f"pinadapt {name} {o}" for o in _value_options(p) if o not in ok]
    assert not missing, "add rows to CLI_CASES for: " + ", ".join(missing)


def test_a_real_process_exits_2_with_one_line():
    # The console entry point in a fresh interpreter: no traceback reaches the terminal.
    proc = subprocess.run(
        [sys.executable, "-m", "pinadapt", "simulate", "--period", "nan"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "pinadapt simulate: error: --period: must be finite (no NaN or infinity)"
    ]
    assert proc.stdout == ""


_FD2_SCRIPT = """
import os, sys
from pinadapt.cli import main
for path in sys.argv[1:]:
    rc = main(["simulate", "--urdf", path])
    sys.stderr.flush()
    os.write(2, f"=== {rc}\\n".encode())
"""


def test_bad_urdf_fd2_is_one_line(d):
    """The real file descriptor 2 of a process (capsys sees only Python's sys.stderr): urdfdom's own lines must not
    reach it, only pinadapt's one line per file."""
    paths = [str(d / name) for name, _, _ in BAD_URDFS]
    proc = subprocess.run([sys.executable, "-c", _FD2_SCRIPT, *paths], capture_output=True, text=True, timeout=300)
    segments, current, rcs = [], [], []
    for line in proc.stderr.splitlines():
        if line.startswith("=== "):
            rcs.append(line[4:])
            segments.append(current)
            current = []
        elif line.strip():
            current.append(line)
    assert rcs == ["2"] * len(paths) and not current, proc.stderr[-3000:]
    for path, lines in zip(paths, segments, strict=True):
        assert len(lines) == 1 and lines[0].startswith("pinadapt simulate: error: URDF file"), (path, lines)
        assert "urdfdom" not in lines[0] and "Error:" not in lines[0], lines


def test_urdfdom_fd2_is_captured_around_the_parse(tmp_path, capfd):
    import pinocchio as pin

    from pinadapt.loading import captured_fd2

    p = tmp_path / "effortnan.urdf"
    p.write_text(one_joint_urdf().replace('effort="100"', 'effort="nan"'))
    with captured_fd2() as said, pytest.raises(ValueError):
        pin.buildModelFromUrdf(str(p))
    assert "effort value (nan) is not a valid float" in said[0]  # urdfdom's message, captured
    assert capfd.readouterr().err == ""  # nothing reached the real fd 2


@pytest.mark.parametrize("memfd", ["missing", "refused"])
def test_fd2_is_captured_in_a_temporary_file_without_memfd(monkeypatch, capfd, memfd):
    from pinadapt.loading import captured_fd2

    if memfd == "missing":
        monkeypatch.delattr(os, "memfd_create", raising=False)
    else:

        def refuse(*args):
            raise PermissionError("memfd_create refused")

        monkeypatch.setattr(os, "memfd_create", refuse, raising=False)
    with captured_fd2() as said:
        os.write(2, b"from C++\n")
    assert said == ["from C++\n"]
    assert capfd.readouterr().err == ""


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads a chmod 000 file anyway")
def test_unreadable_by_permission(d, tmp_path):
    from pinadapt import load_robot

    p = tmp_path / "locked.urdf"
    p.write_text(one_joint_urdf())
    p.chmod(0)
    with pytest.raises(exc.ModelError, match="cannot be read"):
        load_robot(p)


# --------------------------------------------------------------------------------------------- API table
def _api_cases():
    import pinadapt
    from pinadapt.controllers import PaperAdaptive, PDComputedTorque, TVLQRAnalytic, make_controller
    from pinadapt.faults import PayloadPickupPlant
    from pinadapt.identification import RecursiveLeastSquares, perturbation_rls
    from pinadapt.model import RobotModel, load_robot
    from pinadapt.plant import Plant
    from pinadapt.trajectory import BackAndForth, make_trajectory, sample_reference

    Z3, O3 = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
    nan = math.nan
    E = exc

    def traj():
        return make_trajectory("paper", Z3, O3, 1.0)

    def T0():
        return np.zeros((9, 6))

    return [
        # robots and URDF files
        ("load_robot unknown", lambda r, d: load_robot("nope"), E.UnknownNameError, ("valid choices", "puma3")),
        ("load_robot missing", lambda r, d: load_robot(d / "missing.urdf"), E.ModelError, ("does not exist",)),
        ("load_robot folder", lambda r, d: load_robot(d / "dir.urdf"), E.ModelError, ("not a file",)),
        ("load_robot binary", lambda r, d: load_robot(d / "bin.urdf"), E.ModelError, ("cannot be read",)),
        ("load_robot malformed", lambda r, d: load_robot(d / "bad.urdf"), E.ModelError, ("not well-formed",)),
        ("from_urdf no mass", lambda r, d: RobotModel.from_urdf(d / "nomass.urdf"), E.ModelError, ("mass",)),
        ("from_urdf laughs", lambda r, d: RobotModel.from_urdf(d / "laughs.urdf"), E.ModelError, ("DTD",)),
        ("from_urdf escape", lambda r, d: RobotModel.from_urdf(d / "escape.urdf"), E.ModelError, ("outside",)),
        ("payload frame", lambda r, d: load_robot("puma3", payload_frame="nope"), E.UnknownNameError, ("tool",)),
        # derived models
        ("with_payload -1", lambda r, d: r.with_payload(-1.0), E.InvalidParameterError, ("payload", "[0, inf)")),
        ("with_payload nan", lambda r, d: r.with_payload(nan), E.InvalidParameterError, ("finite",)),
        ("with_payload frame", lambda r, d: r.with_payload(1.0, "nope"), E.UnknownNameError, ("'nope'", "tool")),
        ("with_payload offset", lambda r, d: r.with_payload(1.0, offset=(0, 0)), E.InvalidParameterError, ("3",)),
        (
            "with_payload -I",
            lambda r, d: r.with_payload(1.0, inertia=-np.eye(3)),
            E.InvalidParameterError,
            ("payload inertia", "not positive semi-definite"),
        ),
        (
            "with_payload triangle",
            lambda r, d: r.with_payload(1.0, inertia=np.diag([0.01, 0.01, 0.05])),
            E.InvalidParameterError,
            ("payload inertia", "triangle inequality"),
        ),
        ("inertia scale len", lambda r, d: r.with_inertia_scale([1, 1]), E.InvalidParameterError, ("3 values",)),
        ("inertia scale nan", lambda r, d: r.with_inertia_scale(nan), E.InvalidParameterError, ("finite",)),
        ("inertia scale 0", lambda r, d: r.with_inertia_scale(0.0), E.InvalidParameterError, ("> 0",)),
        # plant
        ("Plant period 0", lambda r, d: Plant(r, 0.0), E.InvalidParameterError, ("period", "(0, inf)")),
        ("Plant period nan", lambda r, d: Plant(r, nan), E.InvalidParameterError, ("period", "finite")),
        ("Plant period -1", lambda r, d: Plant(r, -1e-3), E.InvalidParameterError, ("period",)),
        ("Plant substeps", lambda r, d: Plant(r, 1e-3, substeps=0), E.InvalidParameterError, ("substeps",)),
        ("Plant limit len", lambda r, d: Plant(r, 1e-3, torque_limit=[1, 1]), E.InvalidParameterError, ("3",)),
        ("Plant limit nan", lambda r, d: Plant(r, 1e-3, torque_limit=[1, 1, nan]), E.InvalidParameterError, ()),
        ("Plant limit name", lambda r, d: Plant(r, 1e-3, torque_limit="x"), E.InvalidParameterError, ("urdf",)),
        ("Plant quantization", lambda r, d: Plant(r, 1e-3, quantization=-1), E.InvalidParameterError, ("> 0",)),
        ("Plant noise len", lambda r, d: Plant(r, 1e-3, noise_std=(1.0,)), E.InvalidParameterError, ("2",)),
        ("Plant noise neg", lambda r, d: Plant(r, 1e-3, noise_std=(-1, 0)), E.InvalidParameterError, (">= 0",)),
        ("Plant seed", lambda r, d: Plant(r, 1e-3, seed=-1), E.InvalidParameterError, ("seed",)),
        ("Plant viscous len", lambda r, d: Plant(r, 1e-3, viscous=[1, 1]), E.InvalidParameterError, ("3 values",)),
        ("Plant viscous neg", lambda r, d: Plant(r, 1e-3, viscous=-1.0), E.InvalidParameterError, (">= 0",)),
        ("Plant coulomb nan", lambda r, d: Plant(r, 1e-3, coulomb=[0, nan, 0]), E.InvalidParameterError, ("finite",)),
        ("Plant v_s 0", lambda r, d: Plant(r, 1e-3, coulomb_velocity=0.0), E.InvalidParameterError, ("(0, inf)",)),
        ("Plant armature", lambda r, d: Plant(r, 1e-3, armature=[0, -1, 0]), E.InvalidParameterError, (">= 0",)),
        ("Plant lag", lambda r, d: Plant(r, 1e-3, actuator_lag=-1.0), E.InvalidParameterError, ("[0, inf)",)),
        ("Plant lag nan", lambda r, d: Plant(r, 1e-3, actuator_lag=nan), E.InvalidParameterError, ("finite",)),
        ("Plant effects", lambda r, d: Plant(r, 1e-3, effects="nope"), E.UnknownNameError, ("puma560",)),
        ("Plant reset len", lambda r, d: Plant(r, 1e-3).reset(Z3[:2], Z3), E.InvalidParameterError, ("3 values",)),
        (
            "PayloadPickupPlant time",
            lambda r, d: PayloadPickupPlant(r, r.with_payload(1.0), -0.1, period=1e-3),
            E.InvalidParameterError,
            ("[0, inf)",),
        ),
        (
            "PayloadPickupPlant nan",
            lambda r, d: PayloadPickupPlant(r, r.with_payload(1.0), nan, period=1e-3),
            E.InvalidParameterError,
            ("finite",),
        ),
        # trajectories
        ("trajectory unknown", lambda r, d: make_trajectory("nope", Z3, O3, 1), E.UnknownNameError, ("paper",)),
        ("trajectory dur 0", lambda r, d: make_trajectory("paper", Z3, O3, 0), E.InvalidParameterError, ("(0",)),
        ("trajectory dur nan", lambda r, d: make_trajectory("paper", Z3, O3, nan), E.InvalidParameterError, ()),
        ("trajectory len", lambda r, d: make_trajectory("paper", Z3, O3[:2], 1), E.InvalidParameterError, ("3",)),
        ("trajectory q0 nan", lambda r, d: make_trajectory("paper", [0, nan, 0], O3, 1), E.InvalidParameterError, ()),
        (
            "trapezoidal blend",
            lambda r, d: make_trajectory("trapezoidal", Z3, O3, 1, blend=0.7),
            E.InvalidParameterError,
            ("blend",),
        ),
        (
            "trajectory option",
            lambda r, d: make_trajectory("paper", Z3, O3, 1, blend=0.7),
            E.InvalidParameterError,
            ("blend", "not an option of trajectory 'paper'"),
        ),
        ("sample period 0", lambda r, d: sample_reference(traj(), 0.0), E.InvalidParameterError, ("period",)),
        ("sample period nan", lambda r, d: sample_reference(traj(), nan), E.InvalidParameterError, ("finite",)),
        ("back-and-forth 0", lambda r, d: BackAndForth(traj(), 0), E.InvalidParameterError, ("cycles",)),
        ("back-and-forth dwell", lambda r, d: BackAndForth(traj(), 1, -1), E.InvalidParameterError, ("dwell",)),
        # controllers
        ("controller unknown", lambda r, d: make_controller("nope", r), E.UnknownNameError, ("adaptive", "pd")),
        ("controller option", lambda r, d: make_controller("pd", r, bogus=1), E.InvalidParameterError, ("Kp",)),
        ("pd Kp", lambda r, d: PDComputedTorque(r, Kp=-1), E.InvalidParameterError, ("Kp",)),
        ("pd Kp len", lambda r, d: PDComputedTorque(r, Kp=[1, 1]), E.InvalidParameterError, ("3 values",)),
        ("adaptive Q", lambda r, d: PaperAdaptive(r, Q=-0.1), E.InvalidParameterError, ("positive definite",)),
        (
            "adaptive Q indefinite",
            lambda r, d: PaperAdaptive(r, Q=np.diag([1, 1, 1, 1, 1, -1.0])),
            E.InvalidParameterError,
            ("positive definite",),
        ),
        (
            "adaptive Q asymmetric",
            lambda r, d: PaperAdaptive(r, Q=np.eye(6) + np.triu(np.ones((6, 6)), 1)),
            E.InvalidParameterError,
            ("symmetric",),
        ),
        ("adaptive Q shape", lambda r, d: PaperAdaptive(r, Q=np.eye(5)), E.InvalidParameterError, ("shape",)),
        ("adaptive R", lambda r, d: PaperAdaptive(r, R=0.0), E.InvalidParameterError, ("positive definite",)),
        ("adaptive r 0", lambda r, d: PaperAdaptive(r, forgetting=0.0), E.InvalidParameterError, ("(0, 1]",)),
        ("adaptive r > 1", lambda r, d: PaperAdaptive(r, forgetting=1.01), E.InvalidParameterError, ("(0, 1]",)),
        ("adaptive units", lambda r, d: PaperAdaptive(r, units="x"), E.UnknownNameError, ("deg", "si")),
        ("adaptive guard", lambda r, d: PaperAdaptive(r, guard="x"), E.UnknownNameError, ("trace",)),
        ("adaptive P0", lambda r, d: PaperAdaptive(r, P0=math.inf), E.InvalidParameterError, ("finite",)),
        ("adaptive A0", lambda r, d: PaperAdaptive(r, A0=nan), E.InvalidParameterError, ("finite",)),
        ("adaptive A0 1e308", lambda r, d: PaperAdaptive(r, A0=1e308), E.InvalidParameterError, ("A0", "at most")),
        ("adaptive P0 1e308", lambda r, d: PaperAdaptive(r, P0=1e308), E.InvalidParameterError, ("P0", "at most")),
        (
            "adaptive forgetting True",
            lambda r, d: PaperAdaptive(r, forgetting=True),
            E.InvalidParameterError,
            ("forgetting", "expected a number, got True"),
        ),
        (
            "Plant quantization 1e-320",
            lambda r, d: Plant(r, 1e-3, quantization=1e-320),
            E.InvalidParameterError,
            (">= 1e-12",),
        ),
        ("tvlqr Q", lambda r, d: TVLQRAnalytic(r, Q=0.0), E.InvalidParameterError, ("positive definite",)),
        ("tvlqr disc", lambda r, d: TVLQRAnalytic(r, discretization="x"), E.UnknownNameError, ("zoh",)),
        # identification
        ("RLS r 0", lambda r, d: RecursiveLeastSquares(T0(), 1.0, 0.0), E.InvalidParameterError, ("(0, 1]",)),
        ("RLS r < 0", lambda r, d: RecursiveLeastSquares(T0(), 1.0, -0.5), E.InvalidParameterError, ("(0, 1]",)),
        ("RLS r 2", lambda r, d: RecursiveLeastSquares(T0(), 1.0, 2.0), E.InvalidParameterError, ("(0, 1]",)),
        ("RLS r nan", lambda r, d: RecursiveLeastSquares(T0(), 1.0, nan), E.InvalidParameterError, ("finite",)),
        ("RLS P0 neg", lambda r, d: RecursiveLeastSquares(T0(), -1.0), E.InvalidParameterError, ("positive",)),
        (
            "RLS P0 indefinite",
            lambda r, d: RecursiveLeastSquares(T0(), np.diag([1.0] * 8 + [-1.0])),
            E.InvalidParameterError,
            ("positive definite",),
        ),
        ("RLS P0 shape", lambda r, d: RecursiveLeastSquares(T0(), np.eye(2)), E.InvalidParameterError, ("shape",)),
        ("RLS Theta nan", lambda r, d: RecursiveLeastSquares(T0() * nan, 1.0), E.InvalidParameterError, ("finite",)),
        ("RLS guard", lambda r, d: RecursiveLeastSquares(T0(), 1.0, guard="x"), E.UnknownNameError, ("trace",)),
        ("RLS trace_max", lambda r, d: RecursiveLeastSquares(T0(), 1.0, trace_max=0), E.InvalidParameterError, ()),
        ("RLS n = 0", lambda r, d: perturbation_rls(0), E.InvalidParameterError, ("n", ">= 1")),
        (
            "RLS NaN regressor",
            lambda r, d: RecursiveLeastSquares(T0(), 1.0).update(np.full(9, nan), np.zeros(6)),
            E.DivergenceError,
            ("regressor phi is not finite",),
        ),
        (
            "RLS NaN measurement",
            lambda r, d: RecursiveLeastSquares(T0(), 1.0).update(np.ones(9), np.full(6, nan)),
            E.DivergenceError,
            ("a non-finite y",),
        ),
        # settings and run
        ("run unknown field", lambda r, d: pinadapt.run(bogus=1), E.InvalidParameterError, ("unknown fields",)),
        ("run robot", lambda r, d: pinadapt.run(robot="nope"), E.UnknownNameError, ("puma3",)),
        ("run controller", lambda r, d: pinadapt.run(controller="nope"), E.UnknownNameError, ("pd",)),
        ("run trajectory", lambda r, d: pinadapt.run(trajectory="nope"), E.UnknownNameError, ("paper",)),
        ("run period", lambda r, d: pinadapt.run(period=-1e-3), E.InvalidParameterError, ("period",)),
        ("run period nan", lambda r, d: pinadapt.run(period=nan), E.InvalidParameterError, ("finite",)),
        ("run duration", lambda r, d: pinadapt.run(duration=0.0), E.InvalidParameterError, ("duration",)),
        ("run payload", lambda r, d: pinadapt.run(payload=-2.3), E.InvalidParameterError, ("payload",)),
        ("run payload nan", lambda r, d: pinadapt.run(payload=nan), E.InvalidParameterError, ("finite",)),
        ("run frame", lambda r, d: pinadapt.run(payload=1.0, payload_frame="x"), E.UnknownNameError, ("tool",)),
        ("run q0", lambda r, d: pinadapt.run(q0_deg=(0, 0)), E.InvalidParameterError, ("3 values",)),
        ("run inertia", lambda r, d: pinadapt.run(inertia_scale=(1, 1)), E.InvalidParameterError, ("3 values",)),
        ("run cycles", lambda r, d: pinadapt.run(cycles=-1), E.InvalidParameterError, ("cycles",)),
        ("run cycles 1e6", lambda r, d: pinadapt.run(cycles=10**6), E.BudgetError, ("memory", "PINADAPT_MAX_MEMORY")),
        ("run period 1e-9", lambda r, d: pinadapt.run(period=1e-9), E.BudgetError, ("memory",)),
        ("run substeps 1e7", lambda r, d: pinadapt.run(substeps=10**7), E.BudgetError, ("PINADAPT_MAX_SECONDS",)),
        ("run dwell", lambda r, d: pinadapt.run(cycles=1, dwell=nan), E.InvalidParameterError, ("dwell",)),
        (
            "run pickup",
            lambda r, d: pinadapt.run(payload=1.0, payload_pickup_time=-1.0),
            E.InvalidParameterError,
            ("pickup",),
        ),
        ("run option", lambda r, d: pinadapt.run(options={"bogus": 1}), E.InvalidParameterError, ("not an option",)),
        ("run seed", lambda r, d: pinadapt.run(seed=-1), E.InvalidParameterError, ("seed",)),
        ("run plant", lambda r, d: pinadapt.run(plant="nope"), E.UnknownNameError, ("pinocchio", "mujoco")),
        ("run delay", lambda r, d: pinadapt.run(delay=-1), E.InvalidParameterError, ("delay", ">= 0")),
        ("run delay float", lambda r, d: pinadapt.run(delay=0.5), E.InvalidParameterError, ("integer",)),
        ("run armature", lambda r, d: pinadapt.run(armature=(1, 1)), E.InvalidParameterError, ("3 values",)),
        ("run effects", lambda r, d: pinadapt.run(effects="nope"), E.UnknownNameError, ("puma560",)),
        (
            "simulate delay",
            lambda r, d: pinadapt.simulate(
                make_controller("pd", r), Plant(r, 1e-3), sample_reference(traj(), 1e-3), delay=-1
            ),
            E.InvalidParameterError,
            ("delay",),
        ),
        (
            "run settings",
            lambda r, d: pinadapt.run(pinadapt.SimulationSettings(period=0.0)),
            E.InvalidParameterError,
            (),
        ),
    ]


API_CASES = _api_cases()


@pytest.mark.parametrize(("name", "call", "error", "fragments"), API_CASES, ids=[c[0] for c in API_CASES])
def test_api_raises_own_exceptions(name, call, error, fragments, puma, d):
    assert issubclass(error, exc.PinadaptError)
    with pytest.raises(error) as info:
        call(puma, d)
    for frag in fragments:
        assert frag in str(info.value), (frag, str(info.value))


def test_unknown_names_list_every_valid_choice():
    from pinadapt.controllers import CONTROLLERS
    from pinadapt.model import available_robots, load_robot
    from pinadapt.trajectory import TRAJECTORIES, make_trajectory

    with pytest.raises(exc.UnknownNameError) as info:
        load_robot("nope")
    assert info.value.choices == sorted(available_robots())
    with pytest.raises(exc.UnknownNameError) as info:
        make_trajectory("nope", [0], [1], 1.0)
    assert info.value.choices == sorted(TRAJECTORIES)
    import pinadapt

    with pytest.raises(exc.UnknownNameError) as info:
        pinadapt.run(controller="nope")
    assert info.value.choices == sorted(CONTROLLERS)
    assert all(c in str(info.value) for c in CONTROLLERS)
