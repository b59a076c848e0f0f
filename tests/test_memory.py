"""Acting state is one explicit value: ``act(obs, memory) -> (action, plan, memory)``."""

import copy
import json

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.config import ModelConfig, PlannerConfig

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine

CFG = ModelConfig(hidden_dim=32)
# CEM at every decision (no goal unsafe, no steering), so that every plan uses the decision's
# random stream
CEM = PlannerConfig(
    simulations=4, mpc_samples=16, mpc_iterations=2, unc_threshold=2.0, steer_when_safe=False
)


def observations(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return list(rng.uniform(0, 1, size=(n, 60)).astype(np.float32))


def agent_pair() -> tuple[SamilAgent, SamilAgent]:
    """Two separately built agents with the same weights."""
    torch.manual_seed(0)
    a = SamilAgent(CFG)
    a.encoder.fit(torch.rand(200, 60))
    torch.manual_seed(1)  # other random init, then a's weights
    b = SamilAgent(CFG)
    b.load_state_dict(a.state_dict())
    return a, b


def test_memory_round_trips_through_json():
    m = ActingMemory(
        seed=7,
        decisions=3,
        warm=((0.5, -0.25), (1.0, 0.0)),
        escape=(2, (0.3, -0.4)),
        detour=(0.5, 0.25),
        objects=((0.8, 0.05, 1), (-1.2, 0.4, 2)),
    )
    d = json.loads(json.dumps(m.to_dict()))
    assert d == {
        "seed": 7,
        "decisions": 3,
        "warm": [[0.5, -0.25], [1.0, 0.0]],
        "escape": [2, [0.3, -0.4]],
        "detour": [0.5, 0.25],
        "objects": [[0.8, 0.05, 1], [-1.2, 0.4, 2]],
    }
    assert ActingMemory.from_dict(d) == m
    assert ActingMemory.from_dict(ActingMemory().to_dict()) == ActingMemory()
    assert ActingMemory.from_dict({}) == ActingMemory()
    with pytest.raises(AttributeError):
        m.decisions = 4  # frozen


def test_generator_is_a_function_of_seed_and_decisions():
    def draw(m):
        return torch.rand(8, generator=m.generator())

    torch.manual_seed(123)  # the global stream plays no part
    a = draw(ActingMemory(seed=5, decisions=2, warm=((0.0, 0.0),)))
    torch.manual_seed(456)
    b = draw(ActingMemory(seed=5, decisions=2))
    assert torch.equal(a, b)
    assert not torch.equal(a, draw(ActingMemory(seed=5, decisions=3)))
    assert not torch.equal(a, draw(ActingMemory(seed=6, decisions=2)))
    assert not torch.equal(draw(ActingMemory(seed=0, decisions=1)), draw(ActingMemory(seed=1)))


def test_same_seed_and_decisions_give_identical_plans_in_two_agents():
    a, b = agent_pair()
    obs = observations(1)[0]
    m = ActingMemory(seed=11, decisions=4)
    torch.manual_seed(0)
    pa = a.plan(obs, m, CEM, mode="deliberate")
    torch.manual_seed(99)  # a different global RNG state changes nothing
    pb = b.plan(obs, m, CEM, mode="deliberate")
    assert pa.sub_policy == "cem"
    assert pa.to_dict() == pb.to_dict()
    # ... and the random stream is used: another decision count gives other CEM samples
    other = a.plan(obs, ActingMemory(seed=11, decisions=5), CEM, mode="deliberate")
    assert other.goal_index == pa.goal_index  # the search is deterministic
    assert other.actions != pa.actions


def test_act_returns_the_memory_of_the_next_decision():
    a, _ = agent_pair()
    obs = observations(1)[0]
    m0 = ActingMemory(seed=3)
    action, plan, m1 = a.act(obs, m0, CEM)
    assert np.array_equal(action, np.asarray(plan.action, np.float32))
    assert m1.seed == 3 and m1.decisions == 1
    shifted = plan.actions[1:] + plan.actions[-1:]
    assert m1.warm == tuple(tuple(x) for x in shifted) and len(m1.warm) == CEM.horizon
    assert m1.escape is None and plan.escape_next is None
    assert m0 == ActingMemory(seed=3)  # the value passed in is not changed
    _, _, m2 = a.act(obs, m1, CEM)
    assert m2.decisions == 2


def test_the_warm_start_in_memory_is_used_when_it_fits_the_horizon():
    a, _ = agent_pair()
    obs = observations(1)[0]
    cold = a.plan(obs, ActingMemory(seed=3, decisions=1), CEM, mode="intuitive")
    warm = ((1.0, -1.0),) * CEM.horizon
    hot = a.plan(obs, ActingMemory(seed=3, decisions=1, warm=warm), CEM, mode="intuitive")
    assert hot.actions != cold.actions
    # a warm start of another length (the horizon changed) is ignored
    short = ActingMemory(seed=3, decisions=1, warm=warm[:-1])
    assert a.plan(obs, short, CEM, mode="intuitive").actions == cold.actions


def test_deferral_escape_is_carried_by_the_memory():
    a, _ = agent_pair()
    obs = observations(1)[0]
    unsafe = CEM.with_overrides({"unc_threshold": -1.0})  # every goal unsafe: the root defers
    _, plan, m1 = a.act(obs, ActingMemory(seed=1), unsafe, mode="intuitive")
    assert plan.defer_to_human and plan.escape_next is not None
    slot, waypoint = plan.escape_next
    assert m1.escape == (slot, tuple(waypoint))
    _, nxt, _ = a.act(obs, m1, unsafe, mode="intuitive")
    assert nxt.goal_index == slot and np.allclose(nxt.goal, waypoint)


def test_an_episode_replays_from_any_serialized_memory_in_another_agent():
    """The memory is all the acting state: resume an episode in another agent from the JSON
    of the memory at decision 3 and it continues exactly as the first agent did."""
    a, b = agent_pair()
    obs = observations(6, seed=1)
    memory, plans, memories = ActingMemory(seed=21), [], []
    for o in obs:
        memories.append(memory)
        _, plan, memory = a.act(o, memory, CEM)
        plans.append(plan.to_dict())
    assert [m.decisions for m in memories] == list(range(6))
    resumed = ActingMemory.from_dict(json.loads(json.dumps(memories[3].to_dict())))
    for o, want in zip(obs[3:], plans[3:], strict=True):
        _, plan, resumed = b.act(o, resumed, CEM)
        assert plan.to_dict() == want
    assert resumed == memory


def _snapshot(agent: SamilAgent) -> tuple[dict, dict, bool]:
    state = {k: v.clone() for k, v in agent.state_dict().items()}
    attrs = {
        k: copy.deepcopy(v)
        for k, v in vars(agent).items()
        if k not in ("_modules", "_parameters", "_buffers")
    }
    modules = {name: sorted(vars(m)) for name, m in agent.named_modules()}
    return state, attrs, modules


def test_acting_leaves_the_agent_unchanged():
    """No hidden state: weights, buffers and every attribute of every module are the same
    after acting, and acting twice from the same memory gives the same plan."""
    a, _ = agent_pair()
    state0, attrs0, modules0 = _snapshot(a)
    obs = observations(4)
    first = a.plan(obs[0], ActingMemory(seed=2), CEM)
    memory = ActingMemory(seed=2)
    for o in obs:
        for mode in ("auto", "deliberate", "intuitive"):
            a.act(o, memory, CEM, mode=mode)
        _, _, memory = a.act(o, memory, CEM.with_overrides({"unc_threshold": -1.0}))
    state1, attrs1, modules1 = _snapshot(a)
    assert state0.keys() == state1.keys()
    for k in state0:
        assert torch.equal(state0[k], state1[k]), k
    assert attrs1.keys() == attrs0.keys()
    assert attrs1["cfg"] == attrs0["cfg"] == CFG and attrs1["training"] is False
    assert modules1 == modules0  # no module gained an attribute
    assert not hasattr(a, "reset")
    assert a.plan(obs[0], ActingMemory(seed=2), CEM).to_dict() == first.to_dict()
