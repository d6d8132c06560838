"""Optional dependencies: import one, or fail with a one-line install hint naming the extra that provides it."""

from __future__ import annotations

import importlib
from types import ModuleType

from .exceptions import MissingDependencyError

#: The extra of ``pyproject.toml`` that provides each optional top-level module.
EXTRA_OF: dict[str, str] = {
    "meshcat": "viz",
    "trimesh": "viz",
    "collada": "viz",
    "matplotlib": "viz",
    "mujoco": "mujoco",
    "dask": "dask",
    "distributed": "dask",
}


def require(module: str, feature: str) -> ModuleType:
    """Import ``module`` (e.g. ``"meshcat.geometry"``) or raise :class:`~pinadapt.exceptions.MissingDependencyError`.

    Parameters
    ----------
    module : str
        Dotted module name.
    feature : str
        What needs it, for the message (e.g. ``"the viewer"``).

    Returns
    -------
    ModuleType
        The imported module.
    """
    top = module.partition(".")[0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.partition(".")[0] != top:
            raise  # the module is there but something it imports is not: show the real cause
        raise MissingDependencyError(top, EXTRA_OF.get(top, "viz"), feature) from exc
