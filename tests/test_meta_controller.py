"""Eq. 4: the dual-process switch."""

import math

import torch
from hypothesis import given
from hypothesis import strategies as st

from samil_core.meta_controller import System, choose_system

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine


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


def test_plan_applies_eq4_with_the_planners_beta_and_tau():
    """Auto mode deliberates exactly when ``confidence = exp(-beta * unc(s)) < tau``, with
    ``unc(s)`` the largest candidate unc; the planner's beta and tau are the ones used."""
    import numpy as np
    import torch

    from samil_core.agent import SamilAgent
    from samil_core.config import PlannerConfig

    torch.manual_seed(0)
    agent = SamilAgent()
    obs = torch.rand(60, generator=torch.Generator().manual_seed(0)).numpy()
    base = PlannerConfig(simulations=4, mpc_samples=16)
    unc = agent.plan(obs, planner=base, mode="intuitive").unc
    assert 0 < unc < 1
    for beta in (0.5, 4.0):
        conf = math.exp(-beta * unc)
        for tau, system in ((conf * 0.99, "intuitive"), (min(1.0, conf * 1.01), "deliberate")):
            p = agent.plan(obs, planner=base.with_overrides({"beta": beta, "tau": tau}))
            assert p.unc == max(c.unc for c in p.candidates) == unc
            assert p.confidence == conf
            assert p.system == system
            assert (p.simulations > 0) == (system == "deliberate")
    # with no simulations there is no search: System 1 even when eq. 4 asks for System 2
    p = agent.plan(obs, planner=base.with_overrides({"simulations": 0, "tau": 1.0}))
    assert p.system == "intuitive" and p.simulations == 0
    assert np.all([c.visits == 0 for c in p.candidates])


def test_intuitive_system_picks_the_best_unpruned_model_estimate_or_the_prior():
    """System 1: argmax of ``Q = r + discount * V`` over unpruned goals ("model", the default),
    or argmax of pi(g | s) ("prior"); the two differ on some observations."""
    import numpy as np
    import pytest
    import torch

    from samil_core.agent import SamilAgent
    from samil_core.config import PlannerConfig

    torch.manual_seed(0)
    agent = SamilAgent()
    assert PlannerConfig().intuitive_choice == "model"
    base = PlannerConfig(mpc_samples=16)
    differ = 0
    for i in range(20):
        obs = torch.rand(60, generator=torch.Generator().manual_seed(i)).numpy()
        probe = agent.plan(obs, planner=base, mode="intuitive")
        unc = probe.candidate_unc
        # a threshold between the candidates' unc values, so that some goals are pruned
        cut = base.with_overrides({"unc_threshold": float(np.median(unc))})
        chosen = {}
        for choice in ("model", "prior"):
            planner = cut.with_overrides({"intuitive_choice": choice})
            plan = agent.plan(obs, planner=planner, mode="intuitive")
            safe = [c for c in plan.candidates if not c.pruned]
            assert 0 < len(safe) < len(plan.candidates)
            assert all(c.unc <= planner.unc_threshold for c in safe)
            key = (lambda c: c.q) if choice == "model" else (lambda c: c.prior)
            assert plan.goal_index == max(safe, key=key).index
            chosen[choice] = plan.goal_index
        differ += chosen["model"] != chosen["prior"]
    assert differ > 0
    with pytest.raises(ValueError, match="intuitive_choice"):
        PlannerConfig(intuitive_choice="greedy")
