"""Eq. 5 (SPUCT) against a hand-computed tree, and Theorem 1 as a property of strict mode."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from samil_core.spuct import Expansion, SearchParams, search, spuct_scores


def exp_(reward, unc, value, prior=(0.5, 0.5), discount=(1.0, 1.0), tag=None):
    k = len(reward)
    return Expansion(
        reward=np.array(reward, float),
        discount=np.array(discount, float),
        unc=np.array(unc, float),
        prior=np.array(prior, float),
        value=np.array(value, float),
        embedding=np.array([[tag, g] for g in range(k)], dtype=object),
    )


def test_scores_match_formula():
    s = spuct_scores(
        q=np.array([1.0, 1.25]),
        prior=np.array([0.5, 0.5]),
        unc=np.array([0.0, math.log(2)]),
        visits=np.array([1, 2]),
        c_puct=1.0,
        beta=1.0,
    )
    # N(s) = 3: 1 + 0.5 * 1 * sqrt(3) / 2  and  1.25 + 0.5 * 0.5 * sqrt(3) / 3
    assert s == pytest.approx([1.0 + math.sqrt(3) / 4, 1.25 + math.sqrt(3) / 12])


def test_hand_computed_tree():
    """Three simulations, worked out by hand in the comments."""
    root = exp_(reward=[1.0, 0.0], unc=[0.0, math.log(2)], value=[0.0, 2.0], tag="root")
    expanded = []

    def expand(emb):
        expanded.append(tuple(emb[0]))
        return exp_(reward=[0.5, 0.0], unc=[0.0, 0.0], value=[0.0, 0.0], tag="child")

    params = SearchParams(simulations=3, c_puct=1.0, beta=1.0, strict=False, max_depth=2)
    res = search(root, expand, params)
    # sim 1: N(s)=0, scores = Q estimates r + d V = [1, 2] -> goal 1; expand it; backup 0 + 2 = 2
    # sim 2: scores [1 + 0.5, 2 + 0.5*0.5*1/2] = [1.5, 2.125] -> goal 1 -> child node picks its
    #        goal 0 (estimate 0.5), at max depth: backup 0.5 there and 0 + 0.5 at the root
    #        -> root Q(goal 1) = (2 + 0.5) / 2 = 1.25
    # sim 3: scores [1 + 0.5 * sqrt(2), 1.25 + 0.25 * sqrt(2) / 3] = [1.707, 1.368] -> goal 0;
    #        expand; backup 1 + 0 = 1
    assert expanded == [("root", 1), ("root", 0)]
    assert res.visits.tolist() == [1, 2]
    assert res.q == pytest.approx([1.0, 1.25])
    assert res.tree.visits[1].tolist() == [1, 0]
    assert res.tree.value_sum[1, 0] == pytest.approx(0.5)
    assert res.chosen == 1
    assert not res.defer_to_human


def test_paper_formula_can_choose_an_unsafe_goal_and_strict_mode_does_not():
    """The gap in Theorem 1's proof: exp(-beta unc) scales exploration only, Q stays intact."""
    root = exp_(reward=[10.0, 1.0], unc=[0.9, 0.1], value=[0.0, 0.0])
    leaf = lambda emb: exp_(reward=[0.0, 0.0], unc=[0.0, 0.0], value=[0.0, 0.0])  # noqa: E731
    paper = search(root, leaf, SearchParams(simulations=20, strict=False, unc_threshold=0.5))
    assert paper.chosen == 0 and paper.unc[paper.chosen] > 0.5
    strict = search(root, leaf, SearchParams(simulations=20, strict=True, unc_threshold=0.5))
    assert strict.chosen == 1 and strict.pruned.tolist() == [True, False]
    assert strict.visits[0] == 0


def test_strict_mode_defers_when_no_goal_is_safe():
    root = exp_(reward=[1.0, 2.0], unc=[0.8, 0.95], value=[0.0, 0.0])
    leaf = lambda emb: exp_(reward=[0.0, 0.0], unc=[0.0, 0.0], value=[0.0, 0.0])  # noqa: E731
    res = search(root, leaf, SearchParams(simulations=8, strict=True, unc_threshold=0.5))
    assert res.defer_to_human
    assert res.chosen == 0  # the least uncertain


def random_expansion(rng, k):
    prior = rng.dirichlet(np.ones(k))
    return Expansion(
        reward=rng.normal(0, 3, k),
        discount=rng.uniform(0.5, 1.0, k),
        unc=rng.uniform(0, 1, k),
        prior=prior,
        value=rng.normal(0, 3, k),
        embedding=np.arange(k).reshape(k, 1),
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    k=st.integers(2, 7),
    sims=st.integers(1, 40),
    threshold=st.floats(0.05, 0.95),
    depth=st.integers(1, 4),
)
def test_theorem1_strict_mode_chooses_a_safe_goal_whenever_one_exists(
    seed, k, sims, threshold, depth
):
    rng = np.random.default_rng(seed)
    root = random_expansion(rng, k)
    params = SearchParams(simulations=sims, unc_threshold=threshold, strict=True, max_depth=depth)
    res = search(root, lambda emb: random_expansion(rng, k), params)
    if (root.unc <= threshold).any():
        assert res.unc[res.chosen] <= threshold
        assert not res.defer_to_human
    else:
        assert res.defer_to_human
    t = res.tree
    for n in range(t.num_nodes):  # no unsafe edge is ever visited where a safe one exists
        if (t.unc[n] <= threshold).any():
            assert (t.unc[n][t.visits[n] > 0] <= threshold).all()


def test_agent_search_params_come_from_the_planner_config():
    from samil_core.agent import SamilAgent
    from samil_core.config import PlannerConfig

    p = PlannerConfig(
        simulations=5, c_puct=2.5, beta=0.7, unc_threshold=0.3, strict=False, max_depth=2
    )
    assert SamilAgent.search_params(p) == SearchParams(
        simulations=5, c_puct=2.5, beta=0.7, unc_threshold=0.3, strict=False, max_depth=2
    )
