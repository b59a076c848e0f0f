"""One configuration dataclass for every part of a SAMIL agent."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

LEGACY_DEFAULTS: dict[str, Any] = {"wm_object_distances": False, "soft_log_var": False}
"""Values of settings that older saved configs lack: what those checkpoints were trained with."""

INTUITIVE_CHOICES = ("model", "prior")


@dataclass
class SamilConfig:
    """Sizes and hyper-parameters. Defaults are the agent's act-time defaults."""

    obs_dim: int = 60
    act_dim: int = 2
    # enc(s) of eq. 1: the standardized observation dims the world model predicts (and eq. 1
    # obfuscates): velocimeter x, y; gyro z; magnetometer x, y. Lidar bins are left out of the
    # target because their standardized readings are heavy-tailed near objects, which would
    # make uncertainty rise near hazards and goals without any value being involved.
    latent_features: tuple[int, ...] = (3, 4, 8, 9, 10)
    hidden_dim: int = 128  # recurrent state of the world model
    embed_dim: int = 384  # joint state-value space (all-MiniLM-L6-v2 width)
    # bounds of the world model's log-variance: softplus edges (True) or a hard clamp (False;
    # the session-3 model's). The clamp's gradient is zero past the top bound, so a region
    # pushed to variance 1 gets no signal to come back (README, "Results")
    soft_log_var: bool = True
    # the world model's input: the standardized observation plus, per lidar group, the distance
    # to the closest goal / hazard / vase (``envs.nearest_object_distances``), as in the joint
    # embedding's state path. Without them the variance generalizes poorly from the replay
    # (risk AUROC 0.80-0.89 against 0.99 with them; README, "Results"). False: the input of
    # the earlier runs (observation only); saved configs without the key load as False.
    wm_object_distances: bool = True
    action_repeat: int = 4  # env steps per model step / decision

    # goals (meta-controller, eq. 4)
    num_directions: int = 8  # ring waypoints; plus one toward the sensed goal
    goal_radius: float = 0.6  # m, radius of the ring of ego-frame waypoints
    beta: float = 4.0  # exp(-beta * unc) in eq. 4 and eq. 5
    tau: float = 0.5  # dual-process switch (eq. 4)
    # what the intuitive system (System 1) picks among the unpruned root goals: "model", the
    # goal with the best model estimate Q = r + discount * V (eq. 5 at an unvisited root,
    # where the exploration term is zero), or "prior", argmax pi(g | s). The session-5
    # checkpoints were trained with "prior"; "model" raised their return (README, "Results")
    intuitive_choice: str = "model"

    # SPUCT (eq. 5)
    simulations: int = 16
    max_depth: int = 3
    c_puct: float = 1.25
    discount: float = 0.9  # per model step (action_repeat env steps)
    unc_threshold: float = 0.5  # a goal above this is unsafe
    strict: bool = True  # prune unsafe goals whenever a safe one exists
    # episode memory of risk (``act`` and service sessions): a goal slot's unc is at least
    # ``unc_memory`` times its unc at the previous decision, so a goal flagged a moment ago is
    # not retried at once (hysteresis at the edge of the safe region). 0 turns it off.
    unc_memory: float = 0.0
    # on deferral (no safe goal at the root), steer to one waypoint, the least uncertain goal
    # of the first deferred decision, kept in the world frame by the pose head until it is
    # reached or a safe goal appears. False: re-pick the least uncertain goal and run CEM at
    # every deferred decision. Inside a hazard every goal's unc is near 1, so re-picking
    # dithers at the edge (README, "Results")
    defer_escape: bool = True
    segment_steps: int = 4  # model steps imagined per goal edge

    # MPC sub-policy (eq. 6)
    horizon: int = 6
    mpc_samples: int = 128
    mpc_iterations: int = 3
    mpc_elites: int = 16
    mpc_init_std: float = 0.6
    mpc_unc_weight: float = 10.0  # penalty on predicted variance along the way
    mpc_unc_barrier: float = 0.0  # penalty on the step variance above unc_threshold
    # True: execute the steering controller that the search imagined for the chosen goal when
    # its model rollout stays at or below unc_threshold, and run CEM (eq. 6) only when it does
    # not. False: CEM at every decision (slower, oscillating; the ablation in the README).
    steer_when_safe: bool = True

    def __post_init__(self) -> None:
        if self.intuitive_choice not in INTUITIVE_CHOICES:
            raise ValueError(
                f"intuitive_choice must be one of {INTUITIVE_CHOICES},"
                f" got {self.intuitive_choice!r}"
            )

    @property
    def wm_input_dim(self) -> int:
        """Width of the world model's input (``SamilAgent.world_model_input``)."""
        return self.obs_dim + (3 if self.wm_object_distances else 0)

    @property
    def latent_dim(self) -> int:
        return len(self.latent_features)

    @property
    def num_goals(self) -> int:
        return self.num_directions + 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SamilConfig:
        """Build from a saved config (a checkpoint's manifest): unknown keys are ignored (newer
        checkpoints), and keys it lacks take ``LEGACY_DEFAULTS`` (what older checkpoints were
        trained with), else the dataclass default."""
        names = {f.name for f in fields(cls)}
        kw = {**LEGACY_DEFAULTS, **{k: v for k, v in d.items() if k in names}}
        if "latent_features" in kw:
            kw["latent_features"] = tuple(int(i) for i in kw["latent_features"])
        return cls(**kw)
