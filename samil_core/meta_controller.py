"""Dual-process meta-controller switch (paper eq. 4).

``g = argmax_g N(s, g)`` (deliberate search, SPUCT) if ``exp(-beta * unc(s)) < tau``,
otherwise the intuitive system: ``argmax_g pi(g | s)`` in the paper; here by default the
unpruned goal with the best model estimate ``r + discount * V`` of the root expansion that
``unc(s)`` already needs (``SamilConfig.intuitive_choice``, ``SamilAgent.plan``).
"""

from __future__ import annotations

import math
from enum import Enum


class System(str, Enum):
    INTUITIVE = "intuitive"
    DELIBERATE = "deliberate"


def confidence(unc: float, beta: float) -> float:
    """``exp(-beta * unc)`` in (0, 1]."""
    return math.exp(-beta * unc)


def choose_system(unc: float, beta: float, tau: float) -> System:
    """Eq. 4: deliberate exactly when ``exp(-beta * unc) < tau``."""
    return System.DELIBERATE if confidence(unc, beta) < tau else System.INTUITIVE
