"""The robot's visual geometry as triangle meshes, one colour each, in Pinocchio's conventions.

Mesh files (DAE, STL, OBJ, ...) are read with trimesh, one part per material, so multi-material Collada files keep
every part and its colour (meshcat's in-browser Collada path merges the parts into one geometry and loses some of
them); primitives (boxes, cylinders, spheres, capsules, cones) become triangle meshes; a model without visuals is
drawn as a stick figure.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import pinocchio as pin

from ..extras import require


def _trimesh():
    return require("trimesh", "the viewer")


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
class Item:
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
    normals = np.empty_like(normals_sorted, dtype=np.float64)  # bincount with weights: float64 already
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

    trimesh = _trimesh()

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
    key: tuple = (str(p.resolve()), p.stat().st_mtime_ns, tuple(np.asarray(scale, dtype=float).round(12)))
    key += (tuple(np.asarray(color, dtype=float).round(6)), bool(override))
    return list(_mesh_file_parts_cached(*key))


@functools.lru_cache(maxsize=256)
def _mesh_file_parts_cached(path: str, _mtime: int, scale: Any, color: Any, override: bool) -> tuple:
    """(Parsing Collada is slow: each file is read once per process; the parts are never modified.)"""
    trimesh = _trimesh()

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


def _stick_items(model: pin.Model, payload_frame: str | None) -> list[Item]:
    """A stick figure for a model without visuals: a sphere per joint, a cylinder per link."""
    trimesh = _trimesh()

    grey, dark = np.array([0.8, 0.8, 0.82, 1.0]), np.array([0.3, 0.3, 0.33, 1.0])
    items: list[Item] = []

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
        items.append(Item(name, joint, pl, [cast(MeshPart, part)]))

    for j in range(1, model.njoints):
        ball = trimesh.creation.icosphere(subdivisions=2, radius=0.035)
        part = _creased_part(ball.vertices, ball.faces, dark)
        items.append(Item(f"joint_{model.names[j]}", j, pin.SE3.Identity(), [cast(MeshPart, part)]))
        link(f"link_{model.names[j]}", model.parents[j], model.jointPlacements[j].translation)
    if payload_frame and model.existFrame(payload_frame):
        f = model.frames[frame_id(model, payload_frame)]
        link("link_payload", f.parentJoint, f.placement.translation)
    return items


def frame_id(model: pin.Model, name: str) -> int:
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


def robot_items(robot) -> list[Item]:
    vm = getattr(robot, "visual_model", None)
    if vm is None or len(vm.geometryObjects) == 0:
        return _stick_items(robot.model, getattr(robot, "payload_frame", None))
    used: set[str] = set()
    items = []
    for go in vm.geometryObjects:
        parts = _geometry_parts(go)
        if parts:
            items.append(Item(_safe_name(go.name, used), int(go.parentJoint), pin.SE3(go.placement), parts))
    return items


def robot_meshes(robot) -> dict[str, list[MeshPart]]:
    """The meshes the viewer draws for ``robot``, by geometry name (each in its geometry object's frame)."""
    return {it.name: it.parts for it in robot_items(robot)}
