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

Not covered: Pinocchio also searches ``ROS_PACKAGE_PATH`` / ``AMENT_PREFIX_PATH`` for ``package://`` files that
are not in the given folders; the check keeps the *names* inside the allowed folders, so a traversal cannot be
spelled, but a mesh missing from them may still be found in a ROS package on the machine.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from .exceptions import InvalidParameterError, ModelError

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
    """All the checks of this module on a URDF's text, before Pinocchio reads it.

    Refuses a DTD or entity declaration (before parsing), malformed XML, xacro elements and mesh paths outside the
    allowed folders (see :func:`check_mesh_paths`). Returns the resolved mesh paths.

    Raises
    ------
    ModelError
    """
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
    return check_mesh_paths(root, urdf_path, package_dirs)


__all__ = ["allowed_dirs", "check_mesh_paths", "check_urdf", "mesh_candidates", "refuse_dtd"]
