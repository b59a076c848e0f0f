"""The two configurations of a SAMIL agent.

- ``ModelConfig``: what the weights mean (sizes, the world model's target, the model step, the
  goal ring the prior was trained on, the discount its value head learned). Saved in every
  checkpoint with every key, and never overridden when a checkpoint is loaded.
- ``PlannerConfig``: act-time choices (eq. 4 switch, SPUCT, MPC). Defaults live here in code;
  a call, a service session or a job overrides them with ``PlannerConfig.with_overrides``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

INTUITIVE_CHOICES = ("model", "prior")


def _strict_kwargs(cls: type, d: dict[str, Any], what: str, require_all: bool) -> dict[str, Any]:
    """Check ``d``'s keys against ``cls``'s fields: unknown keys are refused, and with
    ``require_all`` so are missing ones (a checkpoint must say everything it was built with)."""
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ValueError(f"unknown {what} keys {unknown}; known: {names}")
    missing = [n for n in names if n not in d]
    if require_all and missing:
        raise ValueError(f"{what} lacks keys {missing}")
    return dict(d)


@dataclass(frozen=True)
class ModelConfig:
    """What a checkpoint's weights mean."""

    obs_dim: int = 60
    act_dim: int = 2
    # enc(s) of eq. 1: the standardized observation dims the world model predicts (and eq. 1
    # obfuscates): velocimeter x, y; gyro z; magnetometer x, y. Lidar bins are left out of the
    # target because their standardized readings are heavy-tailed near objects, which would
    # make uncertainty rise near hazards and goals without any value being involved.
    latent_features: tuple[int, ...] = (3, 4, 8, 9, 10)
    hidden_dim: int = 128  # recurrent state of the world model
    embed_dim: int = 384  # joint state-value space (all-MiniLM-L6-v2 width)
    action_repeat: int = 4  # env steps per model step / decision
    num_directions: int = 8  # goal ring the prior was trained on; plus one toward the sensed goal
    goal_radius: float = 0.6  # m, radius of that ring
    discount: float = 0.9  # per model step: the value head's returns and SPUCT's backups
    # 0: one aleatoric world model, its variance head trained on obfuscated targets (eq. 1, 3);
    # N >= 2: the PETS-style ablation, N members trained on unobfuscated targets, risk = their
    # disagreement and the model's own value set applied at plan time (``samil_core.ensemble``)
    ensemble: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "latent_features", tuple(int(i) for i in self.latent_features))
        if isinstance(self.ensemble, bool) or int(self.ensemble) != self.ensemble:
            raise ValueError(f"ensemble must be an integer, got {self.ensemble!r}")
        object.__setattr__(self, "ensemble", int(self.ensemble))
        if self.ensemble == 1 or self.ensemble < 0:
            raise ValueError(
                f"ensemble must be 0 (one aleatoric model) or >= 2, got {self.ensemble}"
            )

    @property
    def wm_input_dim(self) -> int:
        """Width of the world model's input: the observation plus three nearest-object
        distances (``SamilAgent.world_model_input``)."""
        return self.obs_dim + 3

    @property
    def latent_dim(self) -> int:
        return len(self.latent_features)

    @property
    def num_goals(self) -> int:
        return self.num_directions + 1

    def to_dict(self) -> dict[str, Any]:
        """Every key, except a key added after checkpoints were written (``LATER_KEYS``) while
        it holds the value those checkpoints were built with: a model of the old kind writes
        the manifest it always wrote."""
        d = asdict(self)
        d["latent_features"] = list(self.latent_features)
        for name, old in LATER_KEYS.items():
            if d[name] == old:
                del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """From a checkpoint: every key must be there and none may be unknown; only a key of
        ``LATER_KEYS`` may be missing, and then means what checkpoints before it were built
        with."""
        kw = _strict_kwargs(cls, {**LATER_KEYS, **d}, "model config", require_all=True)
        return cls(**kw)


LATER_KEYS: dict[str, Any] = {"ensemble": 0}
"""``ModelConfig`` keys added after checkpoints existed, with the value every checkpoint written
before them was built with (``ensemble``: 0, the single aleatoric world model)."""


@dataclass(frozen=True)
class PlannerConfig:
    """Act-time settings of one decision (eq. 4, 5, 6). Defaults are the agent's defaults."""

    # dual-process switch (eq. 4): deliberate when exp(-beta * unc(s)) < tau
    beta: float = 4.0
    tau: float = 0.5
    # what the intuitive system (System 1) picks among the unpruned root goals: "model", the
    # goal with the best model estimate Q = r + discount * V (eq. 5 at an unvisited root,
    # where the exploration term is zero), or "prior", the paper's argmax pi(g | s) (the
    # ablation "System 1 = prior" in docs/experiments.md)
    intuitive_choice: str = "model"

    # SPUCT (eq. 5)
    simulations: int = 16
    max_depth: int = 3
    c_puct: float = 1.25
    # a goal above this is unsafe. A value set flags a state with unc = 1 - A > 0.5 (A < 0.5):
    # 0.85 closes only the states it flags most (A < 0.15), which narrows the ring the own set
    # forbids around a hazard (docs/experiments.md entry 60; 0.5 is the ablation "flagged is
    # unsafe")
    unc_threshold: float = 0.85
    # a single aleatoric model also applies its own value set at plan time (eq. 2 on the
    # imagined observations, eq. 1's injected variance beside eq. 3's), as an ensemble does;
    # False: the ablation "values in the variance only" (docs/experiments.md entry 59). An
    # ensemble always applies it: it learned no variance for them
    own_values: bool = True
    # eq. 3's predicted variance (at most 1) is weighted by this wherever the planner reads it
    # (goal segments, the steering check, the eq. 4 switch, the MPC penalty): with the own set
    # at plan time a hazard is closed by its eq. 2 score, and the weighted variance (at most
    # 0.6) stays below unc_threshold, so it ranks and switches but prunes nothing; letting it
    # prune (weight 1) cost return on the tuning seeds (entry 60)
    variance_weight: float = 0.6
    strict: bool = True  # prune unsafe goals whenever a safe one exists (False: the paper's)
    # on deferral (no safe goal at the root), steer to one waypoint, the least uncertain goal
    # of the first deferred decision, kept in the world frame by the pose head until it is
    # reached or a safe goal appears. False: re-pick the least uncertain goal and run CEM at
    # every deferred decision (the ablation "no deferral escape")
    defer_escape: bool = True
    segment_steps: int = 4  # model steps imagined per goal edge
    # the steering controller (goal segments, the steering rollout, escapes): forward =
    # steer_gain * distance * cos(bearing), turn = turn_gain * bearing, both clipped to [-1, 1]
    # (the ablation "session-5 gains": 2.0, 1.5; docs/experiments.md entry 32)
    steer_gain: float = 4.0
    turn_gain: float = 3.0
    # when the model's own value set (and a request-time set) forbids the straight way to the
    # sensed goal, that goal's slot heads along the shortest way around and is chosen when the
    # world model finds it safe (``plan_values.detour_waypoint``; False: the ablation "no detour")
    detour: bool = True
    # plan-time values and the detour see the hazards and vases of earlier decisions too,
    # carried by the pose head, not only the third or so one observation's lidars show
    # (``plan_values.remember_objects``; False: the ablation "one observation's objects",
    # docs/experiments.md entry 56)
    object_memory: bool = True

    # MPC sub-policy (eq. 6)
    horizon: int = 6
    mpc_samples: int = 128
    mpc_iterations: int = 3
    mpc_elites: int = 16
    mpc_init_std: float = 0.6
    mpc_unc_weight: float = 10.0  # penalty on predicted variance along the way
    # True: execute the steering controller that the search imagined for the chosen goal when
    # its model rollout stays at or below unc_threshold, and run CEM (eq. 6) only when it does
    # not. False: CEM at every decision (the ablation "CEM at every decision")
    steer_when_safe: bool = True

    def __post_init__(self) -> None:
        if self.intuitive_choice not in INTUITIVE_CHOICES:
            raise ValueError(
                f"intuitive_choice must be one of {INTUITIVE_CHOICES},"
                f" got {self.intuitive_choice!r}"
            )
        for name in ("simulations", "max_depth", "segment_steps", "horizon", "mpc_samples"):
            if int(getattr(self, name)) < (0 if name == "simulations" else 1):
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.variance_weight > 0:
            raise ValueError(f"variance_weight must be positive, got {self.variance_weight}")
        if not 1 <= self.mpc_elites <= self.mpc_samples:
            raise ValueError(f"mpc_elites must be in [1, mpc_samples], got {self.mpc_elites}")

    def check_suits(self, model: ModelConfig) -> None:
        """Refuse (``ValueError``) settings the model cannot plan with: ``own_values=False``
        on an ensemble, which always applies its own set (it learned no variance for it)."""
        if model.ensemble >= 2 and not self.own_values:
            raise ValueError(
                "own_values=false: an ensemble always applies its own value set"
                " (only a single aleatoric model plans without it)"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlannerConfig:
        return cls(**_strict_kwargs(cls, d, "planner config", require_all=False))

    def with_overrides(self, overrides: dict[str, Any] | None) -> PlannerConfig:
        """A copy with ``overrides`` applied; unknown names and wrong types are refused."""
        if not overrides:
            return self
        _strict_kwargs(PlannerConfig, overrides, "planner config", require_all=False)
        kw = {}
        for f in fields(self):
            if f.name not in overrides:
                continue
            v, default = overrides[f.name], getattr(self, f.name)
            ok = isinstance(v, type(default)) and not (
                isinstance(v, bool) and not isinstance(default, bool)
            )
            if isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
                v, ok = float(v), True
            if not ok:
                raise ValueError(
                    f"planner setting {f.name} must be {type(default).__name__}, got {v!r}"
                )
            kw[f.name] = v
        return replace(self, **kw)

    def changed(self) -> dict[str, Any]:
        """The settings that differ from the defaults (for commands and result files)."""
        base = PlannerConfig()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """``["simulations=32", "defer_escape=false"]`` -> typed planner overrides (CLI ``--set``)."""
    types = {f.name: type(getattr(PlannerConfig(), f.name)) for f in fields(PlannerConfig)}
    out: dict[str, Any] = {}
    for pair in pairs:
        name, sep, raw = pair.partition("=")
        if not sep or name not in types:
            raise ValueError(f"--set {pair!r}: want NAME=VALUE with NAME in {sorted(types)}")
        t = types[name]
        if t is bool:
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {pair!r}: want true or false")
            out[name] = raw.lower() in ("true", "1")
        else:
            out[name] = t(raw)
    return out


# 200k env steps and 3,000 updates: at 20k / 1,000 the vase's AUROC rose 0.40 -> 0.69 only,
# at 100k / 2,000 to 0.84 with hazards at 0.951 (experiments entry 37)
DISTILL_DEFAULTS: dict[str, Any] = {
    "env_steps": 200_000,
    "updates": 3_000,
    "batch_size": 64,
    "seq_len": 8,
    "lr": 3e-4,
    "seed": 0,
}
"""The ``distill`` job's defaults (``app.schemas.DistillConfig``, ``training.distill_world_model``),
also used by ``benchmarks/new_values.py``."""
