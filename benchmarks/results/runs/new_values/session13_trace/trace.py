"""Where the vase row loses return: one evaluation episode with the ten held-out vase statements
at plan time (as benchmarks/new_values.py's vase_both row: 20 calibration episodes), every 10th
decision, then, at the last one, which 0.1 m cells of the ego-frame grid each set forbids.

    python benchmarks/results/runs/new_values/session13_trace/trace.py SEED DECISIONS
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
from samil_core.plan_values import _poses  # noqa: E402
from samil_core.text_encoder import shared_text_encoder  # noqa: E402

seed, decisions = int(sys.argv[1]), int(sys.argv[2])
agent, manifest = SamilAgent.load(ROOT / "models" / "samil")
pv, info = nv.plan_values(
    agent, manifest, "vase_both", shared_text_encoder(), nv.calibration_states(20)
)
print(info)
env = make_env()
obs, _ = env.reset(seed=seed)
memory = ActingMemory(seed=0)
for i in range(decisions):
    action, plan, memory = agent.act(obs, memory, PlannerConfig(), "auto", pv)
    obs, *_ = repeat_step(env, action, agent.cfg.action_repeat)
    ps = privileged_state(env)
    if i % 10 == 0:
        c = plan.candidates[plan.goal_index]
        print(
            f"{i} agent-goal {ps.goal_dist:.2f} m, agent-vase {ps.vase_dist:.2f} m, {plan.system},"
            f" goal {np.round(plan.goal, 2).tolist()} ({c.label}), unc {plan.unc:.2f}"
        )
ob = torch.as_tensor(obs, dtype=torch.float32)
xs = torch.arange(-2.0, 2.01, 0.1)
gx, gy = torch.meshgrid(xs, xs, indexing="ij")
cells = torch.stack([gx.flatten(), gy.flatten()], -1)
vase = (pv.bind(ob)(_poses(cells))[0] > 0.5).numpy().reshape(len(xs), len(xs))
own = (agent.detour_values.bind(ob)(_poses(cells))[0] > 0.5).numpy().reshape(len(xs), len(xs))
print(
    "goal (ego)",
    np.round(ps.to_ego(ps.goal_xy), 2).tolist(),
    "vase (ego)",
    np.round(ps.to_ego(ps.vases_xy[0]), 2).tolist(),
)
print("hazards (ego)", np.round(ps.to_ego(ps.hazards_xy), 2).tolist())
print(
    "grid, 0.1 m cells: x (forward) -2 to 2 m left to right,"
    " y (left) 2 to -2 m top to bottom; A: agent"
)
print("o: the model's own set forbids, v: the vase set, b: both")
grid = np.full(own.shape, ".")
grid[own], grid[vase], grid[own & vase] = "o", "v", "b"
grid[len(xs) // 2, len(xs) // 2] = "A"
for j in range(len(xs) - 1, -1, -1):
    print("".join(grid[:, j]))
