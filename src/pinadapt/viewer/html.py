"""A motion as one self-contained HTML file: meshcat's viewer script, every mesh and the animation, no server.

The page (the package file ``page.html``, a :class:`string.Template`) plays from disk (``file://``) with no network
access. It offers ``window.pinadapt``: ``seek(t)`` (show simulated time ``t`` [s], paused), ``play()``, ``pause()``,
``time()`` and ``ready`` (true once every object is in the scene); meshcat's own controls (play, pause, time slider,
``timeScale``) stay in the panel at the top right.
"""

from __future__ import annotations

import base64
import functools
import html as html_lib
import json
import string
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_text, check_writable
from .commands import Recorder, import_meshcat
from .options import TRAIL_COLOR_ACTUAL, TRAIL_COLOR_REFERENCE, ViewOptions, view_options
from .scene import Scene, check_motion, check_playback, result_motion


def _meshcat_js() -> str:
    meshcat = import_meshcat()
    path = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    return path.read_text(encoding="utf-8").replace("</script", "<\\/script")


@functools.cache
def _page_template() -> string.Template:
    return string.Template(resources.files(__package__).joinpath("page.html").read_text(encoding="utf-8"))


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


def animation_html(robot, t, q, q_ref=None, options: ViewOptions | None = None, **overrides: Any) -> str:
    """The text of a self-contained HTML page playing the motion (see :func:`write_html`)."""
    o = view_options(options, overrides, "animation_html")
    t, q, q_ref = check_motion(robot, t, q, q_ref)
    speed, fps = check_playback(o.speed, o.fps)
    rec = Recorder()
    vis = import_meshcat().Visualizer(window=rec)
    scene = Scene(vis, robot, o)
    scene.display(q[0], q_ref[0] if q_ref is not None else None)
    scene.frame(q if q_ref is None else np.vstack([q, q_ref]))
    scene.set_trails(q, q_ref)
    if len(t) > 1:
        scene.animate(t, q, q_ref, speed=speed, fps=fps, loop=o.loop, play=o.autoplay)
    name = getattr(robot, "name", "robot")
    title = o.title or f"pinadapt: {name}, {t[-1] - t[0]:g} s"
    info = {
        "robot": name,
        "t0": float(t[0]),
        "t1": float(t[-1]),
        "speed": speed,
        "loop": bool(o.loop),
        "fps": fps,
        "offset": [float(x) for x in scene.offset],
        "nodes": [it.name for it in scene.items],
        "trail_frame": scene.trail_frame,
    }
    commands = ",\n".join(f'"{base64.b64encode(c).decode("ascii")}"' for c in rec.commands())
    return _page_template().substitute(
        title=html_lib.escape(title),
        legend=_legend(o.ghost, o.trails and scene.trail_frame is not None, q_ref is not None),
        meshcat_js=_meshcat_js(),
        info=json.dumps(info).replace("</", "<\\/"),
        commands=commands,
    )


def write_html(robot, t, q, q_ref, path: str | Path, options: ViewOptions | None = None, **overrides: Any) -> Path:
    """Write a self-contained HTML animation of a motion (atomically) and return its path.

    The file holds meshcat's viewer script and every mesh and key frame: it plays from disk (``file://``) with no
    server and no network access. Open it in a browser with WebGL.

    Parameters
    ----------
    robot : RobotModel
        The arm (``.model``, ``.visual_model``, ``.payload_frame``).
    t : array_like, shape (N,)
        Strictly increasing sample times [s].
    q : array_like, shape (N, nq)
        Actual configurations (one (nq,) configuration is held still).
    q_ref : array_like, shape (N, nq), or None
        Reference configurations, drawn as a translucent ghost; None for none.
    path : str or Path
        The ``.html`` file to write.
    options : ViewOptions, optional
        How to draw and play the motion (speed, loop, fps, autoplay, ghost, trails, camera, title).
    **overrides
        Fields of :class:`ViewOptions` replacing those of ``options`` (e.g. ``speed=0.5, loop=False``).

    Returns
    -------
    Path
        The file written.
    """
    o = view_options(options, overrides, "write_html")
    path = check_writable(path, "HTML path")
    return atomic_write_text(path, animation_html(robot, t, q, q_ref, o))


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
    robot, t, q, q_ref = result_motion(result, robot, measured)
    if title is None:
        ctrl = getattr(result, "controller", "") or ""
        title = f"pinadapt: {getattr(robot, 'name', 'robot')}" + (f", {ctrl}" if ctrl else "")
        if getattr(result, "diverged", False):
            title += f" (diverged: {result.reason})" if getattr(result, "reason", "") else " (diverged)"
    return write_html(robot, t, q, q_ref, path, title=title, **kwargs)
