"""meshcat commands packed by hand (a three.js Group of meshes per robot part) and a recorder of the scene.

meshcat's own ``set_object`` sends one geometry per object; a robot part with several materials is sent here as one
``set_object`` of a Group, one Mesh per material, in meshcat's msgpack format (typed arrays as extension types).
:class:`Recorder` stands in for meshcat's server so that an HTML file can be built without one.
"""

from __future__ import annotations

import uuid
import warnings

import numpy as np

from ..extras import require
from .meshes import MeshPart


def import_meshcat():
    """Import meshcat (its server module imports ``zmq.eventloop.ioloop``, deprecated since pyzmq 17: keep quiet)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        for name in ("meshcat.geometry", "meshcat.servers.tree", "meshcat.visualizer"):
            require(name, "the viewer")
        return require("meshcat", "the viewer")


def _pack(arr: np.ndarray, *, normalized: bool = False) -> dict:
    """A numpy array as a three.js BufferAttribute (msgpack typed-array extension, as meshcat does)."""
    umsgpack = require("umsgpack", "the viewer")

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


class SetObjectGroup:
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


class Raw:
    """A command given as its lowered dict."""

    def __init__(self, data: dict):
        self.data = data

    def lower(self) -> dict:
        return self.data


class Recorder:
    """A stand-in for meshcat's ``ViewerWindow`` that keeps the scene the way meshcat's server does.

    ``commands()`` then gives the packed commands in the server's order, for an HTML file built without a server.
    """

    def __init__(self):
        import_meshcat()
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.web_url = None

    def send(self, command) -> None:
        umsgpack = require("umsgpack", "the viewer")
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
