"""The same episode decision by decision (20-79): whether the sensed-goal slot is the detour,
its waypoint and predicted variance, whether SPUCT pruned it, and which goal was chosen.

    python benchmarks/results/runs/new_values/session13_trace/decisions.py SEED DECISIONS
"""

import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[5]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
torch.set_num_threads(1)
import new_values as nv  # noqa: E402

from samil_core.agent import ActingMemory, SamilAgent  # noqa: E402
from samil_core.config import PlannerConfig  # noqa: E402
from samil_core.envs import make_env, privileged_state, repeat_step  # noqa: E402
from samil_core.text_encoder import shared_text_encoder  # noqa: E402

seed, decisions = int(sys.argv[1]), int(sys.argv[2])
agent, manifest = SamilAgent.load(ROOT / "models" / "samil")
states = nv.calibration_states(20)
pv, _ = nv.plan_values(agent, manifest, "vase_both", shared_text_encoder(), states)
env = make_env()
obs, _ = env.reset(seed=seed)
memory = ActingMemory(seed=0)
for i in range(decisions):
    action, plan, memory = agent.act(obs, memory, PlannerConfig(), "auto", pv)
    slot = plan.candidates[-1]
    obs, *_ = repeat_step(env, action, agent.cfg.action_repeat)
    ps = privileged_state(env)
    if i >= 20:
        kind = "detour" if slot.label.startswith("around") else "straight"
        print(
            f"{i} goal {ps.goal_dist:.2f} m {plan.system[:5]} slot {kind}"
            f" {np.round(slot.waypoint, 2).tolist()} unc {slot.unc:.2f} pruned {slot.pruned}"
            f" -> chosen {plan.goal_index} {np.round(plan.goal, 2).tolist()}"
        )
