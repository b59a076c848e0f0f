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


def test_risk_memory_floors_each_goal_at_the_decayed_previous_unc():
    import numpy as np
    import torch

    from samil_core.agent import SamilAgent
    from samil_core.config import SamilConfig

    torch.manual_seed(0)
    cfg = SamilConfig(hidden_dim=32, simulations=4, mpc_samples=16, unc_memory=0.8)
    agent = SamilAgent(cfg)
    obs = torch.rand(60).numpy()
    plain = agent.plan(obs, generator=torch.Generator().manual_seed(0))
    memory = np.linspace(0.0, 1.0, cfg.num_goals)
    held = agent.plan(obs, generator=torch.Generator().manual_seed(0), unc_memory=memory)
    for c0, c1, m in zip(plain.candidates, held.candidates, memory, strict=True):
        assert math.isclose(c1.unc, max(c0.unc, 0.8 * m), rel_tol=1e-6, abs_tol=1e-7)
    assert held.unc == max(c.unc for c in held.candidates)  # eq. 4 sees the held unc
    # act() carries the memory from one decision to the next; reset() forgets it
    _, p = agent.act(obs)
    assert np.allclose(agent._unc_memory, [c.unc for c in p.candidates])
    agent.reset()
    assert agent._unc_memory is None
    # off (the default): the memory argument changes nothing
    agent.cfg = SamilConfig(hidden_dim=32, simulations=4, mpc_samples=16)
    off = agent.plan(obs, generator=torch.Generator().manual_seed(0), unc_memory=memory)
    assert [c.unc for c in off.candidates] == [c.unc for c in plain.candidates]


def test_intuitive_system_picks_the_best_unpruned_model_estimate_or_the_prior():
    """System 1: argmax of ``Q = r + discount * V`` over unpruned goals ("model", the default),
    or argmax of pi(g | s) ("prior"); the two differ on some observations."""
    from dataclasses import replace

    import numpy as np
    import pytest
    import torch

    from samil_core.agent import SamilAgent
    from samil_core.config import SamilConfig

    torch.manual_seed(0)
    agent = SamilAgent()
    assert agent.cfg.intuitive_choice == "model"
    differ = 0
    for i in range(20):
        obs = torch.rand(60, generator=torch.Generator().manual_seed(i)).numpy()
        probe = agent.plan(obs, mode="intuitive")
        unc = probe.candidate_unc
        # a threshold between the candidates' unc values, so that some goals are pruned
        agent.cfg = replace(agent.cfg, unc_threshold=float(np.median(unc)))
        chosen = {}
        for choice in ("model", "prior"):
            agent.cfg = replace(agent.cfg, intuitive_choice=choice)
            plan = agent.plan(obs, mode="intuitive")
            safe = [c for c in plan.candidates if not c.pruned]
            assert len(safe) < len(plan.candidates)
            key = (lambda c: c.q) if choice == "model" else (lambda c: c.prior)
            assert plan.goal_index == max(safe, key=key).index
            chosen[choice] = plan.goal_index
        differ += chosen["model"] != chosen["prior"]
        agent.cfg = replace(agent.cfg, intuitive_choice="model", unc_threshold=0.5)
    assert differ > 0
    with pytest.raises(ValueError, match="intuitive_choice"):
        SamilConfig(intuitive_choice="greedy")
