"""Eq. 4: the dual-process switch."""

import math

from hypothesis import given
from hypothesis import strategies as st

from samil_core.meta_controller import System, choose_system


def test_switches_exactly_at_tau():
    beta, tau = 1.0, math.exp(-0.5)
    boundary = 0.5  # exp(-beta * 0.5) == tau exactly
    assert math.exp(-beta * boundary) == tau
    assert choose_system(boundary, beta, tau) is System.INTUITIVE  # not < tau
    assert choose_system(math.nextafter(boundary, 1.0), beta, tau) is System.DELIBERATE
    assert choose_system(math.nextafter(boundary, 0.0), beta, tau) is System.INTUITIVE


@given(unc=st.floats(0, 10), beta=st.floats(0.1, 10), tau=st.floats(0.01, 0.99))
def test_deliberate_iff_confidence_below_tau(unc, beta, tau):
    deliberate = choose_system(unc, beta, tau) is System.DELIBERATE
    assert deliberate == (math.exp(-beta * unc) < tau)
