"""3-D views of a run: a live meshcat viewer bound to 127.0.0.1 and self-contained HTML animations.

Both show the same scene: the robot at the actual configuration ``q``, a translucent ghost of the robot at the
reference ``q_ref``, and the paths of the payload frame under both (the end-effector trails).

* :class:`LiveViewer` starts a meshcat server in a subprocess whose HTTP/websocket and ZeroMQ sockets listen on a
  loopback address only (meshcat 0.3.2's own ``meshcat.Visualizer()`` serves HTTP on every interface), shows
  poses with :meth:`LiveViewer.display` and plays motions with :meth:`LiveViewer.play` (speed factor, looping).
  :meth:`LiveViewer.close` (or leaving its ``with`` block) stops the server process.
* :func:`write_html` writes one HTML file holding meshcat's viewer script and the whole animation: it plays from
  disk, without a server and without any network access. Building it needs no server either.
* :func:`view_result` and :func:`html_from_result` do the same from a :class:`~pinadapt.result.SimulationResult`.

Geometry is converted here rather than by ``pin.visualize.MeshcatVisualizer``: mesh files (DAE, STL, OBJ, ...) are
read with trimesh, one meshcat mesh per material, so multi-material Collada files keep every part and its colour
(meshcat's in-browser Collada path merges the parts into one geometry and loses some of them), and primitives
(boxes, cylinders, spheres, capsules, cones) become triangle meshes in Pinocchio's own conventions.

In the HTML file, ``window.pinadapt`` offers ``seek(t)`` (show simulated time ``t`` [s], paused), ``play()``,
``pause()``, ``time()`` and ``ready`` (true once every object is in the scene); meshcat's own controls (play,
pause, time slider, ``timeScale``) are in the panel at the top right.
"""

from __future__ import annotations

import base64
import functools
import html as html_lib
import ipaddress
import json
import math
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import warnings
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import InvalidParameterError, PinadaptError
from .io import atomic_write_text, check_writable

__all__ = [
    "DEFAULT_GHOST_COLOR",
    "DEFAULT_GHOST_OPACITY",
    "LiveViewer",
    "ViewerError",
    "animation_html",
    "html_from_result",
    "robot_meshes",
    "view_result",
    "write_html",
]

#: Opacity of the reference ghost.
DEFAULT_GHOST_OPACITY = 0.3
#: Colour (RGB in [0, 1]) of the reference ghost; ``None`` keeps the robot's own colours.
DEFAULT_GHOST_COLOR = (0.25, 0.55, 1.0)
#: Trail colours (0xRRGGBB): actual end-effector path, reference end-effector path.
TRAIL_COLOR_ACTUAL = 0xD62728
TRAIL_COLOR_REFERENCE = 0x1F5FD6

_ROOT = "pinadapt"  # under meshcat's /meshcat
_ROBOT = f"{_ROOT}/robot"
_GHOST = f"{_ROOT}/reference"
_TRAILS = f"{_ROOT}/trails"
_MAX_TRAIL_POINTS = 4000
_LOOP_ONCE, _LOOP_REPEAT = 2200, 2201  # THREE.LoopOnce, THREE.LoopRepeat
_FOV_DEG = 40.0  # vertical field of view of the camera (meshcat's default 75 deg distorts close robots)


class ViewerError(PinadaptError):
    """The meshcat server could not be started, or stopped answering."""


# ====================================================================================================== geometry
@dataclass
class MeshPart:
    """One triangle mesh with one colour, in the frame of its geometry object (scale applied).

    Attributes
    ----------
    vertices : (n, 3) float32
    normals : (n, 3) float32, unit vertex normals
    faces : (m, 3) uint32
    color : (4,) RGBA in [0, 1]
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    color: np.ndarray


@dataclass
class _Item:
    """A rigid visual attached to a joint: ``oMi[joint] * placement`` places it."""

    name: str
    joint: int
    placement: pin.SE3
    parts: list[MeshPart]

    @property
    def radius(self) -> float:
        r = [float(np.linalg.norm(p.vertices, axis=1).max()) for p in self.parts if len(p.vertices)]
        return max(r, default=0.0)


def _creased_part(vertices, faces, color, crease_deg: float = 30.0) -> MeshPart | None:
    """A part with vertex normals averaged only over faces within ``crease_deg`` of each other.

    Sharp edges (a cylinder's rim, a box's edges) stay sharp and curved surfaces look smooth: each vertex is split
    into one copy per group of faces meeting at it without a crease.
    """
    verts = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(verts) == 0 or len(faces) == 0:
        return None
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted face normals
    area = np.linalg.norm(fn, axis=1)
    keep = area > 1e-15
    faces, fn, area = faces[keep], fn[keep], area[keep]
    unit = fn / area[:, None]
    corner_vertex = faces.reshape(-1)
    corner_face = np.repeat(np.arange(len(faces)), 3)
    cos_t = math.cos(math.radians(crease_deg))
    # every pair (a, b) of corners at the same vertex: a's normal sums b's face normal if the faces are close
    order = np.argsort(corner_vertex, kind="stable")
    sorted_v = corner_vertex[order]
    starts = np.flatnonzero(np.r_[True, sorted_v[1:] != sorted_v[:-1]])
    sizes = np.diff(np.r_[starts, len(sorted_v)])
    group_of = np.repeat(np.arange(len(starts)), sizes)  # group of each sorted corner
    k = sizes[group_of]
    a = np.repeat(np.arange(len(sorted_v)), k)
    offs = np.arange(len(a)) - np.repeat(np.cumsum(k) - k, k)
    b = starts[group_of[a]] + offs
    fa, fb = corner_face[order[a]], corner_face[order[b]]
    near = np.einsum("ij,ij->i", unit[fa], unit[fb]) >= cos_t
    normals_sorted = np.stack(
        [np.bincount(a[near], weights=fn[fb[near], d], minlength=len(sorted_v)) for d in range(3)], axis=1
    )
    normals = np.empty_like(normals_sorted)
    normals[order] = normals_sorted
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    # merge corners with the same vertex and normal back into shared vertices
    key = np.hstack([corner_vertex[:, None].astype(np.float64), np.round(normals, 4)])
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    first = np.zeros(len(uniq), dtype=np.int64)
    first[inverse[::-1]] = np.arange(len(inverse))[::-1]
    return MeshPart(
        verts[corner_vertex[first]].astype(np.float32),
        normals[first].astype(np.float32),
        inverse.reshape(-1, 3).astype(np.uint32),
        np.asarray(color, dtype=float).reshape(4).clip(0.0, 1.0),
    )


def _trimesh_color(mesh) -> np.ndarray | None:
    """The main colour of a trimesh's visual (material diffuse or face/vertex colours), None if undefined."""
    visual = getattr(mesh, "visual", None)
    if visual is None:
        return None
    c = None
    kind = getattr(visual, "kind", None)
    if kind == "texture" or hasattr(visual, "material"):
        mat = getattr(visual, "material", None)
        c = getattr(mat, "main_color", None) if mat is not None else None
    elif kind in ("face", "vertex") and getattr(visual, "defined", False):
        c = visual.main_color
    if c is None:
        return None
    c = np.asarray(c, dtype=float).reshape(-1)
    if c.size not in (3, 4):
        return None
    if c.size == 3:
        c = np.append(c, 255.0)
    return c / 255.0


def _primitive_parts(geom, color) -> list[MeshPart] | None:
    """Coal primitives as meshes, in coal's conventions (cylinders, cones and capsules along z, centred)."""
    import coal
    import trimesh

    m = None
    if isinstance(geom, coal.Box):
        m = trimesh.creation.box(extents=2.0 * np.asarray(geom.halfSide))
    elif isinstance(geom, coal.Capsule):
        m = trimesh.creation.capsule(height=2.0 * geom.halfLength, radius=geom.radius, count=[32, 32])
        m.apply_translation([0.0, 0.0, -geom.halfLength])
    elif isinstance(geom, coal.Cylinder):
        m = trimesh.creation.cylinder(radius=geom.radius, height=2.0 * geom.halfLength, sections=48)
    elif isinstance(geom, coal.Cone):
        m = trimesh.creation.cone(radius=geom.radius, height=2.0 * geom.halfLength, sections=48)
        m.apply_translation([0.0, 0.0, -geom.halfLength])
    elif isinstance(geom, coal.Sphere):
        m = trimesh.creation.icosphere(subdivisions=3, radius=geom.radius)
    elif isinstance(geom, coal.Ellipsoid):
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(np.asarray(geom.radii))
    if m is None:
        return None
    part = _creased_part(m.vertices, m.faces, color)
    return [part] if part is not None else []


def _coal_mesh_parts(geom, color) -> list[MeshPart] | None:
    """Vertices and triangles of a coal BVH model or convex (what Pinocchio loaded, scale applied), one colour."""
    import coal

    try:
        if isinstance(geom, coal.BVHModelBase):
            verts = np.asarray(geom.vertices(), dtype=float)
            faces = np.array([[t[0], t[1], t[2]] for t in (geom.tri_indices(k) for k in range(geom.num_tris))])
        elif isinstance(geom, coal.ConvexBase):
            verts = np.asarray(geom.points(), dtype=float)
            faces = np.array([[t[0], t[1], t[2]] for t in (geom.polygons(k) for k in range(geom.num_polygons))])
        else:
            return None
    except Exception:  # coal without the accessors
        return None
    if len(verts) == 0 or len(faces) == 0:
        return []
    part = _creased_part(verts, faces, color)
    return [part] if part is not None else []


def _mesh_file_parts(path: str, scale, color, override: bool) -> list[MeshPart]:
    """A mesh file read with trimesh, one part per sub-mesh (Collada: one per material), node transforms applied."""
    p = Path(path)
    key = (str(p.resolve()), p.stat().st_mtime_ns, tuple(np.asarray(scale, dtype=float).round(12)))
    key += (tuple(np.asarray(color, dtype=float).round(6)), bool(override))
    return list(_mesh_file_parts_cached(*key))


@functools.lru_cache(maxsize=256)
def _mesh_file_parts_cached(path: str, _mtime: int, scale: tuple, color: tuple, override: bool) -> tuple:
    """(Parsing Collada is slow: each file is read once per process; the parts are never modified.)"""
    import trimesh

    scale = np.asarray(scale, dtype=float)
    color = np.asarray(color, dtype=float)

    scene = trimesh.load(path, force="scene", process=False)
    parts = []
    for mesh in scene.dump(concatenate=False):
        if not isinstance(mesh, trimesh.Trimesh):
            continue  # points, paths
        c = None if override else _trimesh_color(mesh)
        verts = np.asarray(mesh.vertices, dtype=np.float64) * scale
        faces = np.asarray(mesh.faces, dtype=np.int64)
        if np.prod(scale) < 0:
            faces = faces[:, ::-1]
        # Files often repeat a vertex for every face around it (with that face's normal): weld equal positions,
        # then recompute normals that are smooth up to creases (this also cuts the data several times).
        _, first, inverse = np.unique(np.round(verts, 7), axis=0, return_index=True, return_inverse=True)
        part = _creased_part(verts[first], inverse.reshape(-1)[faces], color if c is None else c)
        if part is not None:
            parts.append(part)
    return tuple(parts)


def _geometry_parts(go) -> list[MeshPart]:
    """Parts of a ``pin.GeometryObject``: primitive, mesh file (trimesh), or the mesh coal loaded."""
    color = np.asarray(go.meshColor, dtype=float)
    scale = np.asarray(go.meshScale, dtype=float)
    override = bool(getattr(go, "overrideMaterial", False))
    path = getattr(go, "meshPath", "") or ""
    geom = go.geometry
    try:
        import coal

        if isinstance(geom, coal.ShapeBase) and not isinstance(geom, coal.ConvexBase):
            parts = _primitive_parts(geom, color)
            if parts is not None:
                return parts
    except ImportError:  # pragma: no cover - pinocchio is built with coal
        pass
    if path and Path(path).is_file():
        try:
            parts = _mesh_file_parts(path, scale, color, override)
            if parts:
                return parts
        except Exception as exc:  # a file trimesh cannot read: fall back to what Pinocchio loaded
            warnings.warn(f"viewer: trimesh cannot read {path!r} ({exc}); using Pinocchio's mesh", stacklevel=3)
    parts = _coal_mesh_parts(geom, color)
    if parts is None:
        warnings.warn(f"viewer: geometry {go.name!r} ({type(geom).__name__}) is not drawn", stacklevel=3)
        return []
    return parts


def _stick_items(model: pin.Model, payload_frame: str | None) -> list[_Item]:
    """A stick figure for a model without visuals: a sphere per joint, a cylinder per link."""
    import trimesh

    grey, dark = np.array([0.8, 0.8, 0.82, 1.0]), np.array([0.3, 0.3, 0.33, 1.0])
    items: list[_Item] = []

    def link(name, joint, p):
        length = float(np.linalg.norm(p))
        if length < 1e-6:
            return
        m = trimesh.creation.cylinder(radius=0.02, height=length, sections=24)
        z = np.array([0.0, 0.0, 1.0])
        d = np.asarray(p, dtype=float) / length
        R = pin.Quaternion.FromTwoVectors(z, d).toRotationMatrix()
        pl = pin.SE3(R, 0.5 * np.asarray(p, dtype=float))
        part = _creased_part(m.vertices, m.faces, grey)
        items.append(_Item(name, joint, pl, [part]))

    for j in range(1, model.njoints):
        ball = trimesh.creation.icosphere(subdivisions=2, radius=0.035)
        part = _creased_part(ball.vertices, ball.faces, dark)
        items.append(_Item(f"joint_{model.names[j]}", j, pin.SE3.Identity(), [part]))
        link(f"link_{model.names[j]}", model.parents[j], model.jointPlacements[j].translation)
    if payload_frame and model.existFrame(payload_frame):
        f = model.frames[_frame_id(model, payload_frame)]
        link("link_payload", f.parentJoint, f.placement.translation)
    return items


def _frame_id(model: pin.Model, name: str) -> int:
    """Index of frame ``name``; the link (BODY) frame when a fixed joint has the same name (``getFrameId`` raises)."""
    ids = [i for i, f in enumerate(model.frames) if f.name == name]
    bodies = [i for i in ids if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or ids)[0]


def _safe_name(name: str, used: set[str]) -> str:
    base = "".join(ch if (ch.isalnum() or ch in "_-.") else "_" for ch in name) or "geom"
    out, k = base, 1
    while out in used:
        k += 1
        out = f"{base}_{k}"
    used.add(out)
    return out


def _robot_items(robot) -> list[_Item]:
    vm = getattr(robot, "visual_model", None)
    if vm is None or len(vm.geometryObjects) == 0:
        return _stick_items(robot.model, getattr(robot, "payload_frame", None))
    used: set[str] = set()
    items = []
    for go in vm.geometryObjects:
        parts = _geometry_parts(go)
        if parts:
            items.append(_Item(_safe_name(go.name, used), int(go.parentJoint), pin.SE3(go.placement), parts))
    return items


def robot_meshes(robot) -> dict[str, list[MeshPart]]:
    """The meshes the viewer draws for ``robot``, by geometry name (each in its geometry object's frame)."""
    return {it.name: it.parts for it in _robot_items(robot)}


# ====================================================================================================== meshcat I/O
def _meshcat():
    """Import meshcat (its server module imports ``zmq.eventloop.ioloop``, deprecated since pyzmq 17: keep quiet)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        import meshcat
        import meshcat.geometry
        import meshcat.servers.tree
        import meshcat.visualizer
    return meshcat


def _pack(arr: np.ndarray, *, normalized: bool = False) -> dict:
    """A numpy array as a three.js BufferAttribute (msgpack typed-array extension, as meshcat does)."""
    import umsgpack

    codes = {
        np.dtype(np.int8): ("Int8Array", 0x11),
        np.dtype(np.uint8): ("Uint8Array", 0x12),
        np.dtype(np.int16): ("Int16Array", 0x13),
        np.dtype(np.uint16): ("Uint16Array", 0x14),
        np.dtype(np.uint32): ("Uint32Array", 0x16),
        np.dtype(np.float32): ("Float32Array", 0x17),
    }
    arr = np.ascontiguousarray(arr)
    name, code = codes[arr.dtype]
    return {
        "itemSize": int(arr.shape[1]) if arr.ndim == 2 else 1,
        "type": name,
        "array": umsgpack.Ext(code, arr.tobytes()),
        "normalized": normalized,
    }


def _hex_color(rgb) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in list(rgb)[:3])
    return (r << 16) | (g << 8) | b


def _material(color, opacity: float, *, ghost: bool) -> dict:
    opacity = float(np.clip(opacity, 0.0, 1.0))
    transparent = opacity < 1.0
    return {
        "type": "MeshPhongMaterial",
        "color": _hex_color(color),
        "emissive": 0,
        "specular": 0x111111,
        "shininess": 30,
        "opacity": opacity,
        "transparent": transparent,
        "depthWrite": not transparent,
        "side": 0 if ghost else 2,  # FrontSide for the ghost (fewer overlapping layers), DoubleSide for the robot
        # the ghost loses depth ties, so that it does not flicker through the robot where the two coincide
        "polygonOffset": ghost,
        "polygonOffsetFactor": 1.0 if ghost else 0.0,
        "polygonOffsetUnits": 4.0 if ghost else 0.0,
    }


class _SetObjectGroup:
    """A ``set_object`` command carrying a three.js Group of meshes (one per part, each with its material)."""

    def __init__(self, path, parts: list[MeshPart], opacity: float, ghost_color=None):
        self.path, self.parts, self.opacity, self.ghost_color = path, parts, opacity, ghost_color

    def lower(self) -> dict:
        geoms, mats, children = [], [], []
        ident = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
        ghost = self.ghost_color is not None or self.opacity < 1.0
        for p in self.parts:
            gid, mid = str(uuid.uuid1()), str(uuid.uuid1())
            index = p.faces.astype(np.uint16 if len(p.vertices) < 65536 else np.uint32)
            normals = np.round(np.clip(p.normals, -1.0, 1.0) * 127.0).astype(np.int8)
            geoms.append(
                {
                    "uuid": gid,
                    "type": "BufferGeometry",
                    "data": {
                        "attributes": {"position": _pack(p.vertices), "normal": _pack(normals, normalized=True)},
                        "index": _pack(index.reshape(-1)),
                    },
                }
            )
            color = p.color[:3] if self.ghost_color is None else self.ghost_color
            opacity = self.opacity * float(p.color[3])
            mats.append(dict(_material(color, opacity, ghost=ghost), uuid=mid))
            children.append(
                {"uuid": str(uuid.uuid1()), "type": "Mesh", "geometry": gid, "material": mid, "matrix": ident}
            )
        obj = {
            "metadata": {"version": 4.5, "type": "Object"},
            "geometries": geoms,
            "materials": mats,
            "object": {"uuid": str(uuid.uuid1()), "type": "Group", "children": children, "matrix": ident},
        }
        return {"type": "set_object", "object": obj, "path": self.path.lower()}


class _Raw:
    """A command given as its lowered dict."""

    def __init__(self, data: dict):
        self.data = data

    def lower(self) -> dict:
        return self.data


class _Recorder:
    """A stand-in for meshcat's ``ViewerWindow`` that keeps the scene the way meshcat's server does.

    ``commands()`` then gives the packed commands in the server's order, for an HTML file built without a server.
    """

    def __init__(self):
        _meshcat()
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.web_url = None

    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        packed = umsgpack.packb(data)
        path = [p for p in str(data.get("path", "")).split("/") if p]
        kind = data["type"]
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed

    def commands(self) -> list[bytes]:
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out


# ====================================================================================================== the scene
def _check_motion(robot, t, q, q_ref) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    nq = robot.model.nq
    try:
        t = np.asarray(t, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError("t", t, f"expected numbers, got {t!r}") from exc
    if t.size == 0:
        raise InvalidParameterError("t", t, "is empty")
    if not np.all(np.isfinite(t)):
        raise InvalidParameterError("t", t, "must be finite (no NaN or infinity)")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise InvalidParameterError("t", t, "must be strictly increasing")

    def conf(name, x):
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(name, x, f"expected numbers, got {x!r}") from exc
        if x.ndim == 1 and x.size == nq:
            x = np.repeat(x[None, :], t.size, axis=0)
        if x.shape != (t.size, nq):
            raise InvalidParameterError(name, x, f"expected shape ({t.size}, {nq}) (len(t), nq), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InvalidParameterError(name, x, "must be finite (no NaN or infinity)")
        return x

    return t, conf("q", q), (None if q_ref is None else conf("q_ref", q_ref))


def _configs(robot, name: str, q) -> np.ndarray:
    """``q`` as an (N, nq) array of finite configurations (one (nq,) configuration gives N = 1)."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, q, f"expected numbers, got {q!r}") from exc
    arr = arr[None, :] if arr.ndim == 1 else arr
    n = len(arr) if arr.ndim == 2 else 0
    return _check_motion(robot, np.arange(max(n, 1), dtype=float), arr, None)[1]


def _resample(model, t, q, times) -> np.ndarray:
    """Configurations at ``times``, interpolated on the configuration manifold."""
    out = np.empty((len(times), model.nq))
    if len(t) == 1:
        out[:] = q[0]
        return out
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    for k, (i, s) in enumerate(zip(idx, times, strict=True)):
        a = float(np.clip((s - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
        out[k] = q[i] if a == 0.0 else (q[i + 1] if a == 1.0 else pin.interpolate(model, q[i], q[i + 1], a))
    return out


class _Scene:
    """Puts one robot (actual + reference ghost + trails) into a meshcat visualizer (a live window or a recorder)."""

    def __init__(
        self,
        vis,
        robot,
        *,
        ghost: bool = True,
        ghost_opacity: float = DEFAULT_GHOST_OPACITY,
        ghost_color=DEFAULT_GHOST_COLOR,
        trails: bool = True,
        trail_frame: str | None = None,
        camera_direction: Sequence[float] = (1.0, -1.3, 0.7),
        background: Sequence[float] | None = (1.0, 1.0, 1.0, 0.86, 0.88, 0.92),
        axes: bool = False,
        grid: bool = True,
    ):
        self.vis = vis
        self.robot = robot
        self.model: pin.Model = robot.model
        self.data = self.model.createData()
        self.items = _robot_items(robot)
        self.ghost = bool(ghost)
        self.ghost_opacity = float(np.clip(ghost_opacity, 0.0, 1.0))
        self.ghost_color = None if ghost_color is None else tuple(float(c) for c in ghost_color)
        self.trails = bool(trails)
        self.trail_frame = trail_frame or getattr(robot, "payload_frame", None)
        if self.trail_frame is not None and not self.model.existFrame(self.trail_frame):
            from .exceptions import UnknownNameError

            raise UnknownNameError("frame", self.trail_frame, [f.name for f in self.model.frames])
        d = np.asarray(camera_direction, dtype=float).reshape(3)
        if not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise InvalidParameterError("camera_direction", camera_direction, "must be a finite non-zero 3-vector")
        self.camera_direction = d / np.linalg.norm(d)
        self.offset = np.zeros(3)
        self.axes = axes
        self.grid = grid
        self._fov_set = False
        self._animated = False
        self._ghost_visible: bool | None = None
        self._load(background)

    # -------------------------------------------------------------- setup
    def _load(self, background) -> None:
        vis = self.vis
        vis[_ROOT].delete()
        for it in self.items:
            vis.window.send(_SetObjectGroup(vis[f"{_ROBOT}/{it.name}"].path, it.parts, 1.0))
            if self.ghost:
                path = vis[f"{_GHOST}/{it.name}"].path
                vis.window.send(_SetObjectGroup(path, it.parts, self.ghost_opacity, self.ghost_color))
        if background is not None:
            bg = list(background)
            top, bottom = bg[:3], bg[3:6] if len(bg) >= 6 else bg[:3]
            vis["/Background"].set_property("top_color", [float(c) for c in top])
            vis["/Background"].set_property("bottom_color", [float(c) for c in bottom])
        vis["/Axes"].set_property("visible", bool(self.axes))
        vis["/Grid"].set_property("visible", False)  # replaced by a grid sized to the robot
        q0 = pin.neutral(self.model)
        self.display(q0, q0 if self.ghost else None)
        self.frame(q0[None, :])

    def frame(self, qs: np.ndarray) -> None:
        """Centre the scene on the robot over configurations ``qs`` and place the camera to see all of it."""
        qs = np.asarray(qs, dtype=float)
        if len(qs) > 60:
            qs = qs[np.linspace(0, len(qs) - 1, 60).round().astype(int)]
        lo, hi, spheres = np.full(3, np.inf), np.full(3, -np.inf), []
        for q in qs:
            for T, r in zip(self._placements(q), (it.radius for it in self.items), strict=True):
                spheres.append((T.translation.copy(), r))
        for c, r in spheres:
            lo, hi = np.minimum(lo, c - r), np.maximum(hi, c + r)
        if not np.all(np.isfinite(lo)):
            lo, hi = -np.ones(3) * 0.5, np.ones(3) * 0.5
        center = 0.5 * (lo + hi)
        radius = max(max((np.linalg.norm(c - center) + r for c, r in spheres), default=0.5), 0.1)
        dist = 1.15 * radius / math.tan(math.radians(_FOV_DEG) / 2.0)
        self.offset = -center
        T = np.eye(4)
        T[:3, 3] = self.offset
        self.vis[_ROOT].set_transform(T)
        self.vis["/Axes"].set_transform(T)
        self._set_grid(center, radius)
        p = dist * self.camera_direction  # world, relative to the centre; meshcat's camera frame is y-up
        camera = self.vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [p[0], p[2], -p[1]])
        if not self._fov_set:
            camera.set_property("fov", _FOV_DEG)
            self._fov_set = True

    def _set_grid(self, center: np.ndarray, radius: float) -> None:
        """A floor grid at z = 0 around the robot (instead of meshcat's 20 m grid, whose long lines some renderers
        drop where they pass behind the camera)."""
        import meshcat.geometry as mg

        if not self.grid:
            return
        spacing = next(s for s in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0) if s >= radius / 6.0)
        n = max(2, int(math.ceil(1.25 * radius / spacing)))
        cx, cy = (round(float(c) / spacing) * spacing for c in center[:2])
        ticks = np.arange(-n, n + 1) * spacing
        segs = []
        for k in ticks:
            segs += [[cx + k, cy - n * spacing, 0.0], [cx + k, cy + n * spacing, 0.0]]
            segs += [[cx - n * spacing, cy + k, 0.0], [cx + n * spacing, cy + k, 0.0]]
        pts = np.asarray(segs, dtype=np.float32).T
        self.vis[f"{_ROOT}/grid"].set_object(
            mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=0xA8ADB8))
        )

    # -------------------------------------------------------------- poses
    def _placements(self, q: np.ndarray) -> list[pin.SE3]:
        pin.forwardKinematics(self.model, self.data, q)
        return [self.data.oMi[it.joint] * it.placement for it in self.items]

    def _show_ghost(self, visible: bool) -> None:
        if visible != self._ghost_visible:  # the server keeps every property sent: send changes only
            self.vis[_GHOST].set_property("visible", visible)
            self._ghost_visible = visible

    def trail_points(self, q: np.ndarray) -> np.ndarray:
        fid = _frame_id(self.model, self.trail_frame)
        out = np.empty((len(q), 3))
        for k, qk in enumerate(q):
            pin.forwardKinematics(self.model, self.data, qk)
            out[k] = pin.updateFramePlacement(self.model, self.data, fid).translation
        return out

    def display(self, q: np.ndarray, q_ref: np.ndarray | None = None) -> None:
        if self._animated:  # a still pose: drop the animation, or its mixer would keep moving the nodes
            self.vis.window.send(_Raw(_animation_command([], play=False, loop=False)))
            self._animated = False
        for it, T in zip(self.items, self._placements(q), strict=True):
            self.vis[f"{_ROBOT}/{it.name}"].set_transform(T.homogeneous)
        if self.ghost:
            self._show_ghost(q_ref is not None)
            if q_ref is not None:
                for it, T in zip(self.items, self._placements(q_ref), strict=True):
                    self.vis[f"{_GHOST}/{it.name}"].set_transform(T.homogeneous)

    def set_trails(self, q: np.ndarray | None, q_ref: np.ndarray | None) -> None:
        import meshcat.geometry as mg

        self.vis[_TRAILS].delete()
        if not self.trails or self.trail_frame is None:
            return
        for name, qq, color in (("actual", q, TRAIL_COLOR_ACTUAL), ("reference", q_ref, TRAIL_COLOR_REFERENCE)):
            if qq is None or len(qq) < 2:
                continue
            if len(qq) > _MAX_TRAIL_POINTS:
                qq = qq[np.linspace(0, len(qq) - 1, _MAX_TRAIL_POINTS).round().astype(int)]
            pts = self.trail_points(qq).T.astype(np.float32)
            line = mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=color, linewidth=2))
            self.vis[f"{_TRAILS}/{name}"].set_object(line)

    # -------------------------------------------------------------- animation
    def animation(self, t, q, q_ref, *, speed: float, fps: float, loop: bool, play: bool = True) -> dict:
        """The ``set_animation`` command of the motion: simulated time t is shown at clip time (t - t0) / speed."""
        t0, t1 = float(t[0]), float(t[-1])
        step = speed / fps  # simulated seconds per animation frame
        n = int(math.floor((t1 - t0) / step + 1e-9)) + 1
        times = t0 + step * np.arange(n)
        frames = list(np.arange(n, dtype=float))
        if times[-1] < t1 - 1e-12:
            times = np.append(times, t1)
            frames.append((t1 - t0) / step)
        clips = []
        sets = [(_ROBOT, _resample(self.model, t, q, times))]
        if self.ghost and q_ref is not None:
            sets.append((_GHOST, _resample(self.model, t, q_ref, times)))
        for root, qs in sets:
            pos = [[[] for _ in self.items], [[] for _ in self.items]]
            for qk in qs:
                for i, T in enumerate(self._placements(qk)):
                    pos[0][i].append([float(x) for x in T.translation])
                    pos[1][i].append([float(x) for x in pin.Quaternion(T.rotation).coeffs()])  # x, y, z, w
            for i, it in enumerate(self.items):
                keys_p = [{"time": f, "value": v} for f, v in zip(frames, pos[0][i], strict=True)]
                keys_q = [{"time": f, "value": v} for f, v in zip(frames, pos[1][i], strict=True)]
                clip = {
                    "fps": fps,
                    "name": "default",
                    "tracks": [
                        {"name": ".position", "type": "vector3", "keys": keys_p},
                        {"name": ".quaternion", "type": "quaternion", "keys": keys_q},
                    ],
                }
                clips.append({"path": self.vis[f"{root}/{it.name}"].path.lower(), "clip": clip})
        return _animation_command(clips, play=play, loop=loop)

    def animate(self, t, q, q_ref, *, speed: float, fps: float, loop: bool, play: bool = True) -> None:
        if self.ghost:
            self._show_ghost(q_ref is not None)
        self.vis.window.send(_Raw(self.animation(t, q, q_ref, speed=speed, fps=fps, loop=loop, play=play)))
        self._animated = True


def _animation_command(clips: list, *, play: bool, loop: bool) -> dict:
    return {
        "type": "set_animation",
        "path": "",
        "animations": clips,
        "options": {
            "play": bool(play),
            "repetitions": float("inf") if loop else 1,
            "loopMode": _LOOP_REPEAT if loop else _LOOP_ONCE,
            "clampWhenFinished": True,
        },
    }


def _check_playback(speed, fps) -> tuple[float, float]:
    from . import validation as val

    speed = val.scalar("speed", speed, low=0.0, low_open=True)
    fps = val.scalar("fps", fps, low=1.0, high=240.0)
    return speed, fps


# ====================================================================================================== HTML
def _meshcat_js() -> str:
    import meshcat

    path = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    return path.read_text(encoding="utf-8").replace("</script", "<\\/script")


_HTML_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="pinadapt.viewer">
<title>{title}</title>
<style>
  html, body {{ margin: 0; height: 100%; overflow: hidden; font-family: sans-serif; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #pinadapt-overlay {{ position: fixed; left: 10px; top: 8px; padding: 6px 9px; border-radius: 4px;
    background: rgba(255, 255, 255, 0.8); color: #222; font-size: 13px; line-height: 1.45; pointer-events: none; }}
  #pinadapt-overlay .swatch {{ display: inline-block; width: 18px; height: 3px; vertical-align: middle; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="pinadapt-overlay"><b>{title}</b><br>{legend}<br><span id="pinadapt-time"></span></div>
<script>
{meshcat_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var info = {info};
  var commands = [
{commands}
  ];
  function bytes(b64) {{
    var s = atob(b64), n = s.length, a = new Uint8Array(n);
    for (var i = 0; i < n; i++) a[i] = s.charCodeAt(i);
    return a;
  }}
  for (var i = 0; i < commands.length; i++) {{
    viewer.handle_command_bytearray(bytes(commands[i]));
    commands[i] = null;
  }}
  var animator = viewer.animator;
  function clipTime(t) {{ return Math.max(0, Math.min(animator.duration, (t - info.t0) / info.speed)); }}
  window.pinadapt = {{
    info: info,
    ready: true,
    time: function () {{ return info.t0 + animator.time * info.speed; }},
    pause: function () {{ animator.pause(); }},
    play: function () {{ animator.play(); }},
    seek: function (t) {{
      animator.pause();
      animator.actions.forEach(function (a) {{ a.enabled = true; a.paused = false; a.play(); }});
      var c = clipTime(t);
      animator.seek(Math.min(c, animator.duration * (1 - 1e-9)));
      animator.display_progress(c);
    }}
  }};
  var label = document.getElementById("pinadapt-time");
  function tick() {{
    var mode = " s  (x" + info.speed + (info.loop ? ", loop)" : ")");
    label.textContent = "t = " + window.pinadapt.time().toFixed(2) + mode;
    requestAnimationFrame(tick);
  }}
  tick();
}})();
</script>
</body>
</html>
"""


def _legend(ghost: bool, trails: bool, has_ref: bool) -> str:
    sw = '<span class="swatch" style="background:#{:06x}"></span>'
    items = ["solid: actual"]
    if ghost and has_ref:
        items.append("translucent: reference")
    if trails:
        items.append(f"{sw.format(TRAIL_COLOR_ACTUAL)} actual path")
        if has_ref:
            items.append(f"{sw.format(TRAIL_COLOR_REFERENCE)} reference path")
    return ", ".join(items)


def animation_html(
    robot,
    t,
    q,
    q_ref=None,
    *,
    speed: float = 1.0,
    loop: bool = True,
    fps: float = 30.0,
    autoplay: bool = True,
    ghost: bool = True,
    ghost_opacity: float = DEFAULT_GHOST_OPACITY,
    ghost_color=DEFAULT_GHOST_COLOR,
    trails: bool = True,
    trail_frame: str | None = None,
    camera_direction: Sequence[float] = (1.0, -1.3, 0.7),
    title: str | None = None,
) -> str:
    """The text of a self-contained HTML page playing the motion (see :func:`write_html`)."""
    t, q, q_ref = _check_motion(robot, t, q, q_ref)
    speed, fps = _check_playback(speed, fps)
    rec = _Recorder()
    vis = _meshcat().Visualizer(window=rec)
    scene = _Scene(
        vis,
        robot,
        ghost=ghost,
        ghost_opacity=ghost_opacity,
        ghost_color=ghost_color,
        trails=trails,
        trail_frame=trail_frame,
        camera_direction=camera_direction,
    )
    scene.display(q[0], q_ref[0] if q_ref is not None else None)
    scene.frame(q if q_ref is None else np.vstack([q, q_ref]))
    scene.set_trails(q, q_ref)
    if len(t) > 1:
        scene.animate(t, q, q_ref, speed=speed, fps=fps, loop=loop, play=autoplay)
    name = getattr(robot, "name", "robot")
    title = title or f"pinadapt: {name}, {t[-1] - t[0]:g} s"
    info = {
        "robot": name,
        "t0": float(t[0]),
        "t1": float(t[-1]),
        "speed": speed,
        "loop": bool(loop),
        "fps": fps,
        "offset": [float(x) for x in scene.offset],
        "nodes": [it.name for it in scene.items],
        "trail_frame": scene.trail_frame,
    }
    commands = ",\n".join(f'"{base64.b64encode(c).decode("ascii")}"' for c in rec.commands())
    return _HTML_TEMPLATE.format(
        title=html_lib.escape(title),
        legend=_legend(ghost, trails and scene.trail_frame is not None, q_ref is not None),
        meshcat_js=_meshcat_js(),
        info=json.dumps(info).replace("</", "<\\/"),
        commands=commands,
    )


def write_html(
    robot,
    t,
    q,
    q_ref,
    path: str | Path,
    *,
    speed: float = 1.0,
    loop: bool = True,
    fps: float = 30.0,
    autoplay: bool = True,
    ghost: bool = True,
    ghost_opacity: float = DEFAULT_GHOST_OPACITY,
    ghost_color=DEFAULT_GHOST_COLOR,
    trails: bool = True,
    trail_frame: str | None = None,
    camera_direction: Sequence[float] = (1.0, -1.3, 0.7),
    title: str | None = None,
) -> Path:
    """Write a self-contained HTML animation of a motion (atomically) and return its path.

    The file holds meshcat's viewer script and every mesh and key frame: it plays from disk (``file://``) with no
    server and no network access. Open it in a browser with WebGL.

    Parameters
    ----------
    robot : RobotModel (``.model``, ``.visual_model``, ``.payload_frame``)
    t : (N,) strictly increasing sample times [s]
    q : (N, nq) actual configurations (one (nq,) configuration is held still)
    q_ref : (N, nq) reference configurations, drawn as a translucent ghost; None for none
    path : the ``.html`` file to write
    speed : simulated seconds per second of playback (2 plays twice as fast)
    loop : play over and over (else once, stopping on the last pose)
    fps : key frames per second of playback (three.js interpolates between them)
    autoplay : start playing when the page opens
    ghost, ghost_opacity, ghost_color : the reference ghost (colour None keeps the robot's colours)
    trails : draw the paths of ``trail_frame`` (default the payload frame) under q and q_ref
    camera_direction : world direction from the centre of the scene to the camera
    title : shown in the page's corner and its title
    """
    path = check_writable(path, "HTML path")
    text = animation_html(
        robot,
        t,
        q,
        q_ref,
        speed=speed,
        loop=loop,
        fps=fps,
        autoplay=autoplay,
        ghost=ghost,
        ghost_opacity=ghost_opacity,
        ghost_color=ghost_color,
        trails=trails,
        trail_frame=trail_frame,
        camera_direction=camera_direction,
        title=title,
    )
    return atomic_write_text(path, text)


# ====================================================================================================== live server
_SERVER_SCRIPT = r"""
import os, sys
host, http_port, zmq_port, parent = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
import tornado.ioloop
from meshcat.servers import zmqserver as z

class LoopbackBridge(z.ZMQWebSocketBridge):
    # meshcat 0.3.2 calls app.listen(port) with no address, which binds every interface: bind `host` only.
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address=host, **kw)
        return app

bridge = LoopbackBridge(
    zmq_url=None if zmq_port == 0 else "tcp://%s:%d" % (host, zmq_port),
    host=host,
    port=None if http_port == 0 else http_port,
)
sys.stdout.write("zmq_url=%s\nweb_url=%s\n" % (bridge.zmq_url, bridge.web_url))
sys.stdout.flush()
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)
os.dup2(null, 2)

def watch_parent():
    if os.getppid() != parent:  # the Python process that started us is gone
        tornado.ioloop.IOLoop.current().stop()

tornado.ioloop.PeriodicCallback(watch_parent, 1000).start()
bridge.run()
"""


def _loopback_host(host: str) -> str:
    if host == "localhost":
        return "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError as exc:
        raise InvalidParameterError("host", host, "expected an IPv4 loopback address such as 127.0.0.1") from exc
    if not (ip.version == 4 and ip.is_loopback):
        raise InvalidParameterError("host", host, "the viewer serves on an IPv4 loopback address only (127.x.x.x)")
    return str(ip)


def _start_server(host: str, port: int, zmq_port: int, timeout: float) -> tuple[subprocess.Popen, str, str]:
    err = tempfile.TemporaryFile()
    args = [sys.executable, "-u", "-c", _SERVER_SCRIPT, host, str(port), str(zmq_port), str(os.getpid())]
    try:
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, start_new_session=True
        )
    except OSError as exc:
        err.close()
        raise ViewerError(f"cannot start the meshcat server: {exc}") from exc
    lines: queue.Queue = queue.Queue()

    def reader():
        for raw in proc.stdout:
            lines.put(raw.decode("utf-8", "replace").strip())
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    try:
        while len(urls) < 2:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise ViewerError(f"the meshcat server did not start within {timeout:g} s") from None
            if line is None:
                proc.wait(timeout=5)
                err.seek(0)
                msg = err.read().decode("utf-8", "replace").strip().splitlines()[-5:]
                raise ViewerError(f"the meshcat server exited with code {proc.returncode}: " + " | ".join(msg))
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
    except BaseException:
        _stop_process(proc)
        raise
    finally:
        err.close()
    return proc, urls["zmq_url"], urls["web_url"]


def _stop_process(proc: subprocess.Popen | None, timeout: float = 5.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout)
    finally:
        if proc.stdout is not None:
            try:
                proc.stdout.close()
            except OSError:
                pass


def _make_window(zmq_url: str, web_url: str, timeout: float):
    _meshcat()
    import zmq
    from meshcat.visualizer import ViewerWindow

    class _Window(ViewerWindow):
        """meshcat's client window with time-outs (a dead server raises instead of hanging) and a close()."""

        def __init__(self):
            self.server_proc = None
            self.zmq_url = zmq_url
            self.web_url = web_url
            self.connect_zmq()

        def connect_zmq(self):
            self.zmq_socket = self.context.socket(zmq.REQ)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
            self.zmq_socket.setsockopt(zmq.SNDTIMEO, int(timeout * 1000))
            self.zmq_socket.connect(self.zmq_url)

        broken = False

        def _call(self, fn, *args):
            if self.broken:
                raise ViewerError(f"the meshcat server at {self.zmq_url} stopped answering")
            try:
                return fn(*args)
            except zmq.Again as exc:
                self.broken = True  # a REQ socket that missed its reply cannot send again
                raise ViewerError(f"the meshcat server at {self.zmq_url} did not answer within {timeout:g} s") from exc

        def send(self, command):
            return self._call(super().send, command)

        def get_scene(self):
            return self._call(super().get_scene)

        def close(self):
            self.zmq_socket.close(linger=0)

    return _Window()


class LiveViewer:
    """A meshcat viewer in the browser, served from 127.0.0.1 only, showing a robot and its reference ghost.

    Parameters
    ----------
    robot : RobotModel
    host : IPv4 loopback address the server listens on (HTTP/websocket and ZeroMQ); nothing else is accepted
    port : HTTP port (None: the first free one from 7000, as meshcat does)
    zmq_port : ZeroMQ port (None: the first free one from 6000)
    open : open :attr:`url` in the default web browser
    ghost, ghost_opacity, ghost_color, trails, trail_frame, camera_direction : as in :func:`write_html`
    timeout : seconds to wait for the server to start and for each answer

    Use it as a context manager, or call :meth:`close`, which stops the server process; a viewer that is garbage
    collected or left at interpreter exit is closed too, and the server stops by itself when its parent dies.

    >>> with LiveViewer(load_robot("puma3")) as v:              # doctest: +SKIP
    ...     print(v.url)
    ...     v.play(t, q, q_ref, speed=0.5, loop=True)
    ...     input("press Enter to stop")
    """

    def __init__(
        self,
        robot,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        zmq_port: int | None = None,
        open: bool = False,
        ghost: bool = True,
        ghost_opacity: float = DEFAULT_GHOST_OPACITY,
        ghost_color=DEFAULT_GHOST_COLOR,
        trails: bool = True,
        trail_frame: str | None = None,
        camera_direction: Sequence[float] = (1.0, -1.3, 0.7),
        timeout: float = 30.0,
    ):
        from . import validation as val

        meshcat = _meshcat()
        self.host = _loopback_host(host)
        http_port = 0 if port is None else int(val.scalar("port", port, low=1, high=65535))
        zport = 0 if zmq_port is None else int(val.scalar("zmq_port", zmq_port, low=1, high=65535))
        timeout = val.scalar("timeout", timeout, low=0.0, low_open=True)
        self._proc, self.zmq_url, self.url = _start_server(self.host, http_port, zport, timeout)
        self._finalizer = weakref.finalize(self, _stop_process, self._proc)
        self._window = None
        self.robot = robot
        try:
            self._window = _make_window(self.zmq_url, self.url, timeout)
            self.vis = meshcat.Visualizer(window=self._window)
            self._scene = _Scene(
                self.vis,
                robot,
                ghost=ghost,
                ghost_opacity=ghost_opacity,
                ghost_color=ghost_color,
                trails=trails,
                trail_frame=trail_frame,
                camera_direction=camera_direction,
            )
        except BaseException:
            self.close()
            raise
        if open:
            import webbrowser

            webbrowser.open(self.url, new=2)

    # -------------------------------------------------------------- lifecycle
    @property
    def pid(self) -> int:
        """Process id of the meshcat server."""
        return self._proc.pid

    @property
    def closed(self) -> bool:
        return self._proc.poll() is not None

    def close(self) -> None:
        """Stop the server process (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None
        self._finalizer()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else self.url
        return f"LiveViewer({getattr(self.robot, 'name', '?')!r}, {state})"

    def _check_open(self) -> None:
        if self._window is None or self.closed:
            raise ViewerError("the viewer is closed")
        if self._window.broken:
            raise ViewerError(f"the meshcat server at {self.zmq_url} stopped answering")

    # -------------------------------------------------------------- showing
    def display(self, q, q_ref=None) -> None:
        """Show the robot at ``q`` and, if given, the reference ghost at ``q_ref`` (stops any animation)."""
        self._check_open()
        _, qq, qr = _check_motion(self.robot, [0.0], q, q_ref)  # one configuration each
        self._scene.display(qq[0], None if qr is None else qr[0])

    def set_trails(self, q=None, q_ref=None) -> None:
        """Draw the end-effector paths of the configurations ``q`` (actual) and ``q_ref`` (reference)."""
        self._check_open()
        q = None if q is None else _configs(self.robot, "q", q)
        q_ref = None if q_ref is None else _configs(self.robot, "q_ref", q_ref)
        self._scene.set_trails(q, q_ref)

    def frame(self, q) -> None:
        """Centre the view on the robot over the configurations ``q`` (nq,) or (N, nq)."""
        self._check_open()
        self._scene.frame(_configs(self.robot, "q", q))

    def play(
        self,
        t,
        q,
        q_ref=None,
        *,
        speed: float = 1.0,
        loop: bool = False,
        fps: float = 30.0,
        stream: bool = False,
        trails: bool = True,
        reframe: bool = True,
    ) -> None:
        """Play a motion.

        By default the motion goes to the browser as a meshcat animation (the call returns at once; the browser
        plays it, and replays it when the page is reloaded). With ``stream=True`` this call sends the poses itself
        in real time and returns when the motion ends (with ``loop=True``: on KeyboardInterrupt).

        Parameters
        ----------
        t, q, q_ref : as in :func:`write_html`
        speed : simulated seconds per second of playback
        loop : play over and over
        fps : key frames (or, when streaming, poses) per second of playback
        trails : draw the end-effector paths of the motion
        reframe : centre the view on the motion
        """
        self._check_open()
        t, q, q_ref = _check_motion(self.robot, t, q, q_ref)
        speed, fps = _check_playback(speed, fps)
        sc = self._scene
        if reframe:
            sc.frame(q if q_ref is None else np.vstack([q, q_ref]))
        sc.set_trails(q, q_ref) if trails else sc.set_trails(None, None)
        if not stream:
            sc.display(q[0], None if q_ref is None else q_ref[0])
            if len(t) > 1:
                sc.animate(t, q, q_ref, speed=speed, fps=fps, loop=loop)
            return
        times = np.arange(t[0], t[-1], speed / fps)
        times = np.append(times, t[-1]) if len(times) == 0 or times[-1] < t[-1] else times
        qs = _resample(self.robot.model, t, q, times)
        qrs = None if q_ref is None else _resample(self.robot.model, t, q_ref, times)
        try:
            while True:
                start = time.perf_counter()
                for k in range(len(times)):
                    delay = start + (times[k] - t[0]) / speed - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    sc.display(qs[k], None if qrs is None else qrs[k])
                if not loop:
                    break
        except KeyboardInterrupt:
            return

    def static_html(self) -> str:
        """The current scene as one HTML page (meshcat's ``static_html``, asked of the server)."""
        self._check_open()
        return self.vis.static_html()


# ====================================================================================================== results
def _result_motion(result, robot, measured: bool):
    """(robot, t, q, q_ref) of a SimulationResult: the valid samples, the true state unless ``measured``."""
    from .model import load_robot

    if robot is None or isinstance(robot, (str, os.PathLike)):
        name = robot if robot is not None else result.robot
        if not name:
            raise InvalidParameterError("robot", robot, "the result names no robot: pass one")
        robot = load_robot(name)
    t = np.asarray(result.t, dtype=float)
    q = np.asarray(result.q, dtype=float)
    q_true = np.asarray(getattr(result, "q_true", np.zeros(0)), dtype=float)
    if not measured and q_true.shape == q.shape:
        q = q_true
    q_ref = np.asarray(result.q_ref, dtype=float)
    if q_ref.shape != q.shape:
        q_ref = None
    n = len(t)
    steps = int(getattr(result, "steps", 0) or 0)
    if 0 < steps + 1 < n:
        n = steps + 1
    ok = np.isfinite(t[:n]) & np.all(np.isfinite(q[:n]), axis=1)
    if q_ref is not None:
        ok &= np.all(np.isfinite(q_ref[:n]), axis=1)
    bad = np.flatnonzero(~ok)
    n = int(bad[0]) if bad.size else n
    if n == 0:
        raise InvalidParameterError("result", result, "has no finite sample to show")
    return robot, t[:n], q[:n], (None if q_ref is None else q_ref[:n])


def view_result(
    result,
    robot=None,
    *,
    speed: float = 1.0,
    loop: bool = True,
    fps: float = 30.0,
    measured: bool = False,
    viewer: LiveViewer | None = None,
    open: bool = False,
    **viewer_kwargs,
) -> LiveViewer:
    """Play a :class:`~pinadapt.result.SimulationResult` in a :class:`LiveViewer` and return the viewer.

    ``robot`` is a RobotModel, a name for :func:`~pinadapt.model.load_robot`, or None for ``result.robot``.
    The robot is drawn at the plant's true state ``q_true`` (``measured=True``: at the measured ``q``), the ghost at
    ``q_ref``; a diverged run is shown up to its last finite sample. Pass ``viewer`` to reuse a running viewer;
    otherwise a new one is started (close it, or use it in a ``with`` block).
    """
    robot, t, q, q_ref = _result_motion(result, robot, measured)
    own = viewer is None
    if own:
        viewer = LiveViewer(robot, open=open, **viewer_kwargs)
    try:
        viewer.play(t, q, q_ref, speed=speed, loop=loop, fps=fps)
    except BaseException:
        if own:
            viewer.close()
        raise
    return viewer


def html_from_result(
    result,
    robot,
    path: str | Path,
    *,
    measured: bool = False,
    title: str | None = None,
    **kwargs,
) -> Path:
    """Write a :class:`~pinadapt.result.SimulationResult` as a self-contained HTML animation (see :func:`write_html`).

    ``robot`` as in :func:`view_result`; ``kwargs`` go to :func:`write_html` (speed, loop, fps, ghost, ...).
    """
    path = check_writable(path, "HTML path")
    robot, t, q, q_ref = _result_motion(result, robot, measured)
    if title is None:
        ctrl = getattr(result, "controller", "") or ""
        title = f"pinadapt: {getattr(robot, 'name', 'robot')}" + (f", {ctrl}" if ctrl else "")
        if getattr(result, "diverged", False):
            title += f" (diverged: {result.reason})" if getattr(result, "reason", "") else " (diverged)"
    return write_html(robot, t, q, q_ref, path, title=title, **kwargs)
