"""Loading a URDF without trusting it: nothing in the file is executed, expanded or fetched.

A URDF is text from anywhere (a download, a colleague's repository). :func:`check_urdf` runs before Pinocchio sees
the file and refuses:

- a DTD or an entity declaration (``<!DOCTYPE``, ``<!ENTITY``): no entity expansion, so no "billion laughs"
  (exponential expansion) and no external entity (``SYSTEM "file:///etc/passwd"``) can reach a parser;
- xacro elements (``<xacro:include>``, ``<xacro:macro>``, ...): pinadapt never runs xacro, whose ``$(...)``
  substitutions can run commands; such a file must be expanded by the user first;
- a ``<mesh filename=...>`` that resolves (after ``os.path.realpath``, so ``..`` and symbolic links count) outside
  the allowed folders: the package folders given, or by default the URDF's own folder; and any URL scheme other
  than ``package://``, ``model://`` and ``file://`` (nothing is fetched from a network).

Mesh resolution mirrors Pinocchio's ``retrieveResourcePath`` (pinocchio/parsers/utils.hxx): ``package://p/x``
and ``model://p/x`` are looked up as ``dir/p/x`` in each package folder, ``file://x`` is ``x`` as written, a
relative ``x`` is ``dir/x`` in each package folder, an absolute ``/x`` is itself. Every candidate must lie inside
an allowed folder; a mesh need not exist (the dynamics load without it, the viewers fall back to frames).

:func:`check_structure` then checks what urdfdom would otherwise report with several lines of its own on fd 2 (or
accept without a word): unknown joint types, duplicate names, a missing parent or child, several roots, no link,
absurd nesting, numbers that are not finite, a revolute or prismatic joint without ``<limit>``, a zero joint axis,
``effort`` <= 0, a mass that is not finite, inertias that are not positive semi-definite or violate the triangle
inequality, a floating or planar joint (an unactuated base that pinadapt would drive as if actuated), a ``<mimic>``
naming no joint. It returns the URDF's degrees of freedom, for the memory budget.

Not covered: Pinocchio also searches ``ROS_PACKAGE_PATH`` / ``AMENT_PREFIX_PATH`` for ``package://`` files that
are not in the given folders; the check keeps the *names* inside the allowed folders, so a traversal cannot be
spelled, but a mesh missing from them may still be found in a ROS package on the machine.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn

import numpy as np

from .exceptions import InvalidParameterError, ModelError
from .validation import inertia_problem

#: Namespace of xacro's elements.
XACRO_NS = "http://www.ros.org/wiki/xacro"
#: URL schemes a mesh filename may use; ``package`` and ``model`` search the package folders.
MESH_SCHEMES = ("package", "model", "file")

_DTD = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


def refuse_dtd(text: str, path: str | Path = "<string>") -> None:
    """Raise :class:`ModelError` if ``text`` declares a DTD or an entity (checked before any XML parsing)."""
    m = _DTD.search(text)
    if m:
        line = text.count("\n", 0, m.start()) + 1
        raise ModelError(
            f"URDF file {str(path)!r}: DTD/entity declarations are not accepted (<!{m.group(1)} on line {line}); "
            "pinadapt never expands entities",
            path=str(path),
        )


def allowed_dirs(urdf_path: str | Path, package_dirs: Sequence[str | Path] | None = None) -> list[str]:
    """The folders meshes may come from: ``package_dirs`` (each must be a folder) or the URDF's own folder.

    Returns the real paths (``os.path.realpath``), in order.
    """
    if package_dirs:
        out = []
        for d in package_dirs:
            if not os.path.isdir(d):
                raise InvalidParameterError("package dir", str(d), f"{str(d)!r} is not a folder")
            out.append(os.path.realpath(d))
        return out
    return [os.path.realpath(Path(urdf_path).parent if str(Path(urdf_path).parent) else ".")]


def mesh_candidates(filename: str, dirs: Sequence[str]) -> list[str]:
    """The real paths Pinocchio may read for a mesh ``filename``, given the package folders ``dirs``.

    Raises
    ------
    ModelError
        For a URL scheme other than :data:`MESH_SCHEMES` (``http://`` and the like are never fetched).
    """
    m = _SCHEME.match(filename)
    if m:
        scheme, rest = m.group(1), filename[m.end() :]
        if scheme not in MESH_SCHEMES:
            raise ModelError(
                f"mesh {filename!r}: the scheme {scheme + '://'!r} is not accepted "
                f"(accepted: {', '.join(s + '://' for s in MESH_SCHEMES)}, or a plain path)"
            )
        if scheme == "file":
            return [os.path.realpath(rest)]
        return [os.path.realpath(os.path.join(d, rest)) for d in dirs]
    if os.path.isabs(filename):
        return [os.path.realpath(filename)]
    return [os.path.realpath(os.path.join(d, filename)) for d in dirs]


def _inside(path: str, folder: str) -> bool:
    try:
        return os.path.commonpath([path, folder]) == folder
    except ValueError:  # different drives
        return False


def check_mesh_paths(
    root: ET.Element, urdf_path: str | Path, package_dirs: Sequence[str | Path] | None = None
) -> list[str]:
    """Check that every ``<mesh filename=...>`` of a parsed URDF resolves inside the allowed folders.

    Parameters
    ----------
    root : the URDF's ``<robot>`` element.
    urdf_path : the URDF file (its folder is the default allowed folder).
    package_dirs : folders for ``package://`` and relative mesh paths (default: the URDF's folder).

    Returns
    -------
    The real path of every candidate of every mesh, in file order.

    Raises
    ------
    ModelError
        Naming the mesh, where it resolves and the allowed folders.
    """
    dirs = allowed_dirs(urdf_path, package_dirs)
    out: list[str] = []
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename")
        if not filename:
            raise ModelError(f"URDF file {str(urdf_path)!r}: a <mesh> has no filename", path=str(urdf_path))
        try:
            candidates = mesh_candidates(filename, dirs)
        except ModelError as exc:
            raise ModelError(f"URDF file {str(urdf_path)!r}: {exc}", path=str(urdf_path)) from exc
        for c in candidates:
            if not any(_inside(c, d) for d in dirs):
                raise ModelError(
                    f"URDF file {str(urdf_path)!r}: mesh {filename!r} resolves to {c!r}, outside the allowed "
                    f"folders {', '.join(repr(d) for d in dirs)} (give the mesh's folder with --package-dir)",
                    path=str(urdf_path),
                )
        out.extend(candidates)
    return out


def check_urdf(text: str, urdf_path: str | Path, package_dirs: Sequence[str | Path] | None = None) -> list[str]:
    """All the safety checks of this module on a URDF's text, before Pinocchio reads it.

    Refuses a DTD or entity declaration (before parsing), malformed XML, xacro elements and mesh paths outside the
    allowed folders (see :func:`check_mesh_paths`). Returns the resolved mesh paths.

    Raises
    ------
    ModelError
    """
    return parse_urdf(text, urdf_path, package_dirs)[1]


def parse_urdf(
    text: str, urdf_path: str | Path, package_dirs: Sequence[str | Path] | None = None
) -> tuple[ET.Element, list[str]]:
    """Parse a URDF's text once, with the safety checks of :func:`check_urdf`: (the root element, mesh paths)."""
    refuse_dtd(text, urdf_path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"URDF file {str(urdf_path)!r} is not well-formed XML: {exc}", path=str(urdf_path)) from exc
    for el in root.iter():
        if isinstance(el.tag, str) and el.tag.startswith("{" + XACRO_NS + "}"):
            raise ModelError(
                f"URDF file {str(urdf_path)!r} contains xacro element <xacro:{el.tag.split('}', 1)[1]}>: pinadapt "
                "never runs xacro; expand the file first (xacro file.urdf.xacro > file.urdf)",
                path=str(urdf_path),
            )
    return root, check_mesh_paths(root, urdf_path, package_dirs)


# ------------------------------------------------------------------------------------------------ structure
#: Joint types of the URDF format, and the degrees of freedom of each.
JOINT_DOFS = {"revolute": 1, "continuous": 1, "prismatic": 1, "fixed": 0, "floating": 6, "planar": 3}
#: Joint types pinadapt drives (the others are an unactuated base).
ACTUATED_TYPES = ("revolute", "continuous", "prismatic")
#: Deepest element nesting accepted (a URDF needs 4-6 levels: robot/link/visual/geometry/mesh).
MAX_DEPTH = 64
#: Relative tolerance of the triangle inequality of principal moments (rounding of the printed inertias).
TRIANGLE_RTOL = 1e-6


@dataclass
class UrdfStructure:
    """What :func:`check_structure` found: joint types by name, the movable joints, the mimic-coupled ones."""

    joint_types: dict[str, str] = field(default_factory=dict)
    movable: list[str] = field(default_factory=list)
    mimic: list[str] = field(default_factory=list)  # each mimic joint and the joint it follows, in file order
    dofs: int = 0


def _fail(path, msg: str, link: str | None = None) -> NoReturn:
    raise ModelError(f"URDF file {str(path)!r}: {msg}", path=str(path), link=link)


def _numbers(path, el: ET.Element, attr: str, what: str, count: int, default: str | None = None) -> np.ndarray:
    raw = el.get(attr, default)
    if raw is None:
        _fail(path, f"{what} has no {attr}=")
    parts = raw.split()
    try:
        vals = np.array([float(x) for x in parts])
    except ValueError:
        vals = np.full(0, np.nan)
    if len(parts) != count or len(vals) != count or not np.all(np.isfinite(vals)):
        _fail(path, f"{what} {attr}={raw!r}: expected {count} finite number{'s' if count > 1 else ''}")
    return vals


def _depth(root: ET.Element) -> int:
    """The deepest nesting of elements, without recursion."""
    deepest, stack = 0, [(root, 1)]
    while stack:
        el, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            break
        stack.extend((c, d + 1) for c in el)
    return deepest


def _check_inertial(path, link: str, inertial: ET.Element) -> float:
    """The link's mass [kg], after checking the numbers of its ``<inertial>``."""
    what = f"link {link!r}"
    for o in inertial.iter("origin"):
        _numbers(path, o, "xyz", f"{what} <inertial><origin>", 3, "0 0 0")
        _numbers(path, o, "rpy", f"{what} <inertial><origin>", 3, "0 0 0")
    m_el = inertial.find("mass")
    mass = 0.0 if m_el is None else float(_numbers(path, m_el, "value", f"{what} <mass>", 1)[0])
    if mass < 0:
        _fail(path, f"{what} has a negative mass {mass:g} kg", link)
    i_el = inertial.find("inertia")
    if i_el is None:
        return mass
    v = {
        k: float(_numbers(path, i_el, k, f"{what} <inertia>", 1, "0")[0])
        for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
    }
    I = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    problem = inertia_problem(I, TRIANGLE_RTOL)
    if problem:
        _fail(path, f"{what}: {problem}", link)
    return mass


def check_structure(root: ET.Element, urdf_path: str | Path) -> UrdfStructure:
    """Check the URDF's tree, names and numbers before Pinocchio (urdfdom) reads the file.

    Raises
    ------
    ModelError
        Naming the link or joint and the problem (see the module's docstring for the list).
    """
    path = urdf_path
    if root.tag != "robot":
        _fail(path, f"root element is <{root.tag}>, expected <robot>")
    if not root.get("name"):
        _fail(path, "<robot> has no name")
    if _depth(root) > MAX_DEPTH:
        _fail(path, f"elements are nested more than {MAX_DEPTH} deep; a URDF needs about 6 levels")
    links: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            _fail(path, "a <link> has no name")
        if name in links:
            _fail(path, f"two links are named {name!r}", name)
        links[name] = el
    if not links:
        _fail(path, "the robot has no <link>")
    out = UrdfStructure()
    children: dict[str, str] = {}
    for j in root.findall("joint"):
        name, jtype = j.get("name"), j.get("type")
        if not name:
            _fail(path, "a <joint> has no name")
        if name in out.joint_types:
            _fail(path, f"two joints are named {name!r}")
        if jtype not in JOINT_DOFS:
            _fail(path, f"joint {name!r} has type {jtype!r}; valid types: {', '.join(sorted(JOINT_DOFS))}")
        out.joint_types[name] = jtype
        what = f"joint {name!r}"
        ends = {}
        for end in ("parent", "child"):
            e = j.find(end)
            ln = e.get("link") if e is not None else None
            if not ln:
                _fail(path, f"{what} has no <{end} link=...>")
            if ln not in links:
                _fail(path, f"{what}: its {end} link {ln!r} is not defined")
            ends[end] = ln
        if ends["child"] in children:
            _fail(path, f"link {ends['child']!r} is the child of two joints, {children[ends['child']]!r} and {name!r}")
        children[ends["child"]] = name
        for o in j.findall("origin"):
            _numbers(path, o, "xyz", f"{what} <origin>", 3, "0 0 0")
            _numbers(path, o, "rpy", f"{what} <origin>", 3, "0 0 0")
        if jtype in ("floating", "planar"):
            _fail(
                path,
                f"{what} is {jtype}: an unactuated base that pinadapt would drive as if it had motors; pinadapt "
                "controls fixed-base arms (make the joint fixed, or remove it)",
            )
        if jtype == "fixed":
            continue
        axis = j.find("axis")
        a = _numbers(path, axis, "xyz", f"{what} <axis>", 3, "1 0 0") if axis is not None else np.array([1.0, 0, 0])
        if not np.linalg.norm(a) > 1e-12:
            xyz = axis.get("xyz") if axis is not None else None
            _fail(path, f"{what} has a zero axis xyz={xyz!r}: give the direction it turns or slides about")
        limit = j.find("limit")
        if limit is None and jtype != "continuous":
            _fail(path, f"{what} ({jtype}) has no <limit>: give lower, upper, effort [N m or N] and velocity")
        if limit is not None:
            lo, hi = (float(_numbers(path, limit, k, f"{what} <limit>", 1, "0")[0]) for k in ("lower", "upper"))
            effort = float(_numbers(path, limit, "effort", f"{what} <limit>", 1)[0])
            _numbers(path, limit, "velocity", f"{what} <limit>", 1)
            if jtype != "continuous" and lo > hi:
                _fail(path, f"{what}: lower limit {lo:g} is above the upper limit {hi:g}")
            if not effort > 0:
                _fail(
                    path,
                    f"{what} has effort={limit.get('effort')!r}: no torque at all; give its rated effort "
                    f"[{'N' if jtype == 'prismatic' else 'N m'}] (> 0)",
                )
        mim = j.find("mimic")
        if mim is not None:
            for n in (mim.get("joint"), name):
                if n and n not in out.mimic:
                    out.mimic.append(n)
        out.movable.append(name)
        out.dofs += JOINT_DOFS[jtype]
    for name in out.mimic:
        if name not in out.joint_types:
            _fail(path, f"a <mimic> names joint {name!r}, which is not defined")
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        _fail(path, f"{len(roots)} links have no parent ({', '.join(map(repr, roots[:5]))}); a robot is one tree")
    for name, el in links.items():
        inertial = el.find("inertial")
        if inertial is not None:
            _check_inertial(path, name, inertial)
    return out


__all__ = [
    "UrdfStructure",
    "allowed_dirs",
    "check_mesh_paths",
    "check_structure",
    "check_urdf",
    "mesh_candidates",
    "parse_urdf",
    "refuse_dtd",
]
