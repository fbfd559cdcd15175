"""Gaussian noise for the sensors: the standard library's draws, from compiled code.

``random.Random.gauss`` is written in Python: called from the compiled plant side it was
a fifth of a lockstep tick (the current ADC draws once per sample). :class:`Gauss` makes
the same draws from the same generator, bit for bit (tests/test_plant.py checks it
against ``random.Random.gauss``): Box-Muller on two uniforms, the second value of each
pair kept for the next call, as ``random.py`` does.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Final

#: 2 pi, as random.py computes it
TWOPI: Final = 2.0 * math.pi


class Gauss:
    """``draw(mu, sigma)``: what ``rng.gauss(mu, sigma)`` would return. It takes over the
    generator's pending second value; from then on the generator's own ``gauss()`` must
    not be called (the pair's second value lives here, not in the generator)."""

    def __init__(self, rng: random.Random) -> None:
        self._random: Callable[[], float] = rng.random
        # random.py's pending second value (not in the stubs), taken over
        spare = getattr(rng, "gauss_next", None)
        rng.__dict__["gauss_next"] = None
        self._has_spare = spare is not None
        self._spare: float = 0.0 if spare is None else float(spare)

    def draw(self, mu: float, sigma: float) -> float:
        if self._has_spare:
            self._has_spare = False
            z = self._spare
        else:
            x2pi = self._random() * TWOPI
            g2rad = math.sqrt(-2.0 * math.log(1.0 - self._random()))
            z = math.cos(x2pi) * g2rad
            self._spare = math.sin(x2pi) * g2rad
            self._has_spare = True
        return mu + z * sigma
