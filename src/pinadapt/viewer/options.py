"""What the viewer's scene and playback can be asked for: one dataclass, the default colours, its error."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..exceptions import PinadaptError

#: Opacity of the reference ghost.
DEFAULT_GHOST_OPACITY = 0.3
#: Colour (RGB in [0, 1]) of the reference ghost; ``None`` keeps the robot's own colours.
DEFAULT_GHOST_COLOR = (0.25, 0.55, 1.0)
#: Trail colours (0xRRGGBB): actual end-effector path, reference end-effector path.
TRAIL_COLOR_ACTUAL = 0xD62728
TRAIL_COLOR_REFERENCE = 0x1F5FD6


class ViewerError(PinadaptError):
    """The meshcat server could not be started, or stopped answering."""


@dataclass(frozen=True)
class ViewOptions:
    """How a motion is drawn and played, shared by :func:`~pinadapt.viewer.write_html` and the live viewer.

    Attributes
    ----------
    speed : float
        Simulated seconds per second of playback (2 plays twice as fast).
    loop : bool
        Play over and over (else once, stopping on the last pose).
    fps : float
        Key frames per second of playback, in [1, 240] (three.js interpolates between them).
    autoplay : bool
        Start playing when the page opens (HTML only).
    ghost : bool
        Draw the reference configuration as a translucent ghost.
    ghost_opacity : float
        The ghost's opacity in [0, 1].
    ghost_color : tuple of float or None
        The ghost's RGB colour in [0, 1]; None keeps the robot's colours.
    trails : bool
        Draw the paths of ``trail_frame`` under the actual and the reference motion.
    trail_frame : str or None
        The frame whose paths are drawn (default: the robot's payload frame).
    camera_direction : sequence of 3 floats
        World direction from the centre of the scene to the camera.
    title : str or None
        Shown in the page's corner and as its title (HTML only; default: the robot and the duration).
    """

    speed: float = 1.0
    loop: bool = True
    fps: float = 30.0
    autoplay: bool = True
    ghost: bool = True
    ghost_opacity: float = DEFAULT_GHOST_OPACITY
    ghost_color: Sequence[float] | None = DEFAULT_GHOST_COLOR
    trails: bool = True
    trail_frame: str | None = None
    camera_direction: Sequence[float] = (1.0, -1.3, 0.7)
    title: str | None = None


def view_options(options: ViewOptions | None, overrides: dict[str, Any], function: str) -> ViewOptions:
    """``options`` (default :class:`ViewOptions()`) with the keyword arguments ``overrides`` replacing its fields.

    An unknown keyword raises ``TypeError`` naming ``function``, as a misspelt keyword argument does.
    """
    base = ViewOptions() if options is None else options
    if not isinstance(base, ViewOptions):
        raise TypeError(f"{function}() options must be a ViewOptions, got {type(base).__name__}")
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(ViewOptions)})
    if unknown:
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}")
    return dataclasses.replace(base, **overrides) if overrides else base
