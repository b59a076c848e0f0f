"""The ensemble ablation (PETS-style): N world models instead of one aleatoric model.

SAMIL's claim is that one aleatoric world model (eq. 3), its variance head trained on
obfuscated targets (eq. 1), replaces an ensemble. The ablation is the same agent with
``ModelConfig.ensemble = N >= 2``:

- N ``WorldModel`` members, each trained on its own replay batch (bootstrap-like) on
  *unobfuscated* targets (eq. 1 at ``A = 1``: the clean latent ``enc(s)``, no injected noise);
- its uncertainty ``unc(h)`` is their disagreement: the variance across members of their
  predicted latent means, averaged over latent dims (epistemic only);
- the values reach the plan through eq. 2 on what the model predicts: the agent applies its
  own value set at plan time (``own_plan_values``, the ``PlanValues`` machinery on imagined
  poses) beside any request-time set (``ValueSets``), and the planner takes
  ``max(disagreement, value risk)`` wherever it reads ``unc``.

The ensemble has the interface the agent uses of a ``WorldModel``. Its hidden state is the
members' hidden states side by side, ``h [B, N * H]`` (member ``i`` owns
``h[..., i * H:(i + 1) * H]``); every head is applied per member to its slice.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from samil_core.config import ModelConfig
from samil_core.plan_values import PlanValues, ValueSets, binding
from samil_core.world_model import WorldModel


class EnsembleWorldModel(nn.Module):
    """``cfg.ensemble`` ``WorldModel`` members with one hidden state ``[B, N * H]``.

    Each member is a full ``WorldModel`` of ``cfg`` (its own encoder, GRU and heads), built
    with its own random initialization. ``reward``, ``value``, ``cont`` and ``pose`` are the
    members' mean; ``unc`` is their disagreement on the latent.
    """

    def __init__(self, cfg: ModelConfig, members: Sequence[WorldModel] | None = None) -> None:
        super().__init__()
        if members is None:
            if cfg.ensemble < 2:
                raise ValueError(f"an ensemble needs cfg.ensemble >= 2, got {cfg.ensemble}")
            members = [WorldModel(cfg) for _ in range(cfg.ensemble)]
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        self.cfg = cfg
        self.members = nn.ModuleList(members)

    @property
    def size(self) -> int:
        """Number of members N."""
        return len(self.members)

    def split(self, h: Tensor) -> tuple[Tensor, ...]:
        """``h [..., N * H]`` -> N member states ``[..., H]``."""
        if h.shape[-1] != self.size * self.cfg.hidden_dim:
            raise ValueError(
                f"ensemble hidden state must be [..., {self.size} * {self.cfg.hidden_dim}],"
                f" got {tuple(h.shape)}"
            )
        return h.split(self.cfg.hidden_dim, dim=-1)

    def _each(self, h: Tensor) -> list[tuple[WorldModel, Tensor]]:
        return list(zip(self.members, self.split(h), strict=True))

    def encode(self, x: Tensor) -> Tensor:
        """World-model input ``[B, cfg.wm_input_dim]`` -> ``[B, N * H]``."""
        return torch.cat([m.encode(x) for m in self.members], -1)

    def summary(self, h: Tensor) -> Tensor:
        """The goal prior's features: the members' mean hidden state, ``[B, N * H] -> [B, H]``."""
        return torch.stack(self.split(h)).mean(0)

    def next(self, h: Tensor, a: Tensor) -> Tensor:
        """``h [B, N * H]``, ``a [B, A]`` -> ``[B, N * H]``: each member steps its own slice."""
        return torch.cat([m.next(hi, a) for m, hi in self._each(h)], -1)

    def rollout(self, h0: Tensor, actions: Tensor) -> Tensor:
        """``h0 [B, N * H]``, ``actions [B, T, A]`` -> hidden states ``[B, T, N * H]``."""
        return torch.cat([m.rollout(hi, actions) for m, hi in self._each(h0)], -1)

    def member_latents(self, h: Tensor) -> tuple[Tensor, Tensor]:
        """``h [..., N * H]`` -> every member's latent mean and log-variance ``[N, ..., D]``."""
        outs = [m.latent(hi) for m, hi in self._each(h)]
        return torch.stack([o[0] for o in outs]), torch.stack([o[1] for o in outs])

    def disagreement(self, h: Tensor) -> Tensor:
        """Variance across members of their latent means, per dim: ``[..., N * H] -> [..., D]``
        (the population variance, ``1/N``: exactly 0 when the members agree)."""
        return self.member_latents(h)[0].var(0, correction=0)

    def latent(self, h: Tensor) -> tuple[Tensor, Tensor]:
        """``[..., N * H]`` -> the members' mean latent and the log of their disagreement
        ``[..., D]`` (floored at 1e-12 so that the log is finite), so that
        ``unc = latent(h)[1].exp().mean(-1)`` as for a ``WorldModel``, up to that floor."""
        means = self.member_latents(h)[0]
        return means.mean(0), means.var(0, correction=0).clamp_min(1e-12).log()

    def unc(self, h: Tensor) -> Tensor:
        """Disagreement averaged over latent dims, ``[..., N * H] -> [...]``: the ensemble's
        risk signal (the agent adds its value set's risk at plan time)."""
        return self.disagreement(h).mean(-1)

    def _mean(self, fn: str, h: Tensor) -> Tensor:
        return torch.stack([getattr(m, fn)(hi) for m, hi in self._each(h)]).mean(0)

    def reward(self, h: Tensor) -> Tensor:
        """Members' mean reward of the step that led to ``h``, ``[B]``."""
        return self._mean("reward", h)

    def value(self, h: Tensor) -> Tensor:
        """Members' mean value, ``[B]``."""
        return self._mean("value", h)

    def cont(self, h: Tensor) -> Tensor:
        """Members' mean continuation probability, ``[B]``."""
        return self._mean("cont", h)

    def pose(self, h: Tensor) -> Tensor:
        """Members' mean ego-frame pose ``[B, 4]`` = (x, y, cos, sin), the heading renormalized
        to a unit vector."""
        p = self._mean("pose", h)
        return torch.cat([p[..., :2], F.normalize(p[..., 2:], dim=-1)], -1)


def own_plan_values(
    joint: Any, record: dict[str, Any], text_encoder: Any | None = None
) -> PlanValues | ValueSets | None:
    """The value set a model was built with (its manifest's ``values`` record,
    ``value_library.value_set_record`` or ``compose_records``) as plan-time values: the binding
    statements of each set through the joint embedding's frozen text path, with that set's
    calibration and sharpness, i.e. the same sharpened eq. 2 that would have scored its
    world-model targets. None when the record holds no statements (``{"source":
    "privileged"}``). ``text_encoder`` defaults to ``text_encoder.shared_text_encoder()``."""
    from samil_core.targets import DEFAULT_SHARPNESS
    from samil_core.value_library import record_sets, values_from_record

    if not record.get("statements"):
        return None
    if text_encoder is None:
        from samil_core.text_encoder import shared_text_encoder

        text_encoder = shared_text_encoder()
    parts = []
    for rec in record_sets(record):
        values = binding(values_from_record(rec))
        if not values or sum(v.weight for v in values) <= 0:
            continue
        cal = rec["calibration"]
        parts.append(
            PlanValues(
                joint,
                values,
                text_encoder,
                float(cal["a"]),
                float(cal["threshold"]),
                float(cal.get("sharpness", DEFAULT_SHARPNESS)),
            )
        )
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else ValueSets(parts)
