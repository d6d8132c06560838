"""A loop delay of D periods for the tests, as the shared convention defines it, wrapped around a controller: at
step k its ``compute`` receives the state measured at step max(k - D, 0); ``observe`` passes through."""

from __future__ import annotations

import numpy as np

from pinadapt.controllers import Controller


class Delayed(Controller):
    """``inner`` seeing the measurements D periods late (the plant's own delay, where it has one, is the same)."""

    def __init__(self, inner: Controller, delay: int):
        super().__init__(inner.model)
        self.inner, self.delay, self.name = inner, delay, inner.name

    def reset(self, reference) -> None:
        self.inner.reset(reference)
        self._hist: list[tuple[np.ndarray, np.ndarray]] = []

    def compute(self, k, q, v):
        self._hist.append((np.array(q, copy=True), np.array(v, copy=True)))
        return self.inner.compute(k, *self._hist[max(k - self.delay, 0)])

    def observe(self, k, tau) -> None:
        self.inner.observe(k, tau)

    def diagnostics(self):
        return self.inner.diagnostics()

    def settings(self):
        return self.inner.settings()
