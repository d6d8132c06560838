"""3-D views of a run: a live meshcat viewer bound to 127.0.0.1 and self-contained HTML animations.

Both show the same scene: the robot at the actual configuration ``q``, a translucent ghost of the robot at the
reference ``q_ref``, and the paths of the payload frame under both (the end-effector trails). How it is drawn and
played is one :class:`ViewOptions`; every function also takes its fields as keyword arguments.

* :class:`LiveViewer` serves the scene from a meshcat server process on a loopback address only
  (:mod:`~pinadapt.viewer.live`, :mod:`~pinadapt.viewer.server`).
* :func:`write_html` writes one HTML file holding meshcat's viewer script and the whole animation: it plays from
  disk, without a server and without any network access (:mod:`~pinadapt.viewer.html`).
* :func:`view_result` and :func:`html_from_result` do the same from a :class:`~pinadapt.result.SimulationResult`.
* :func:`robot_meshes` gives the triangle meshes drawn for a robot (:mod:`~pinadapt.viewer.meshes`).

The viewer needs the ``viz`` extra (meshcat, trimesh, pycollada): ``pip install 'pinadapt[viz]'``.
"""

from __future__ import annotations

from .html import animation_html, html_from_result, write_html
from .live import LiveViewer, view_result
from .meshes import MeshPart, robot_meshes
from .options import (
    DEFAULT_GHOST_COLOR,
    DEFAULT_GHOST_OPACITY,
    TRAIL_COLOR_ACTUAL,
    TRAIL_COLOR_REFERENCE,
    ViewerError,
    ViewOptions,
)

__all__ = [
    "DEFAULT_GHOST_COLOR",
    "DEFAULT_GHOST_OPACITY",
    "TRAIL_COLOR_ACTUAL",
    "TRAIL_COLOR_REFERENCE",
    "LiveViewer",
    "MeshPart",
    "ViewOptions",
    "ViewerError",
    "animation_html",
    "html_from_result",
    "robot_meshes",
    "view_result",
    "write_html",
]
