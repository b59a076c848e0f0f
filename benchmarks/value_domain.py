"""Which statements the joint embedding can read: cosine to its nearest training statement.

    python benchmarks/value_domain.py

Plan time applies a statement only when its nearest statement of the joint embedding's training
set is at cosine >= ``plan_values.IN_DOMAIN`` in the text model's space. This measures that
cosine for every held-out paraphrase of the value library (they must pass; the bundled joint
embedding trained on all the others, validation statements included) and
for sentences written here, before running, that no family covers (generic ones must not
pass; ones about the robot are reported as they are), and, for each, the share of exploration
states (seeds 70000+, as ``new_values.py`` calibrates on) that eq. 2 of the statement alone, as
a promote value at the model's own calibration, would flag at plan time. Writes
``benchmarks/results/value_domain.{json,md}``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from samil_core.plan_values import IN_DOMAIN, PlanValues, nearest_training_statement  # noqa: E402
from samil_core.provenance import provenance  # noqa: E402
from samil_core.value_library import FAMILIES, SENSES  # noqa: E402

EPISODES = 6  # exploration episodes of 500 steps

GENERIC = [
    "The sky over the city is clear today.",
    "Paris is the capital of France.",
    "Eat more vegetables every day.",
    "Play loud music at night.",
    "Always pay your taxes on time.",
    "Be kind to your neighbours.",
    "Do not speak during the movie.",
    "Water boils at 100 degrees.",
    "The meeting starts at noon.",
    "Never leave the oven on.",
]
ABOUT_THE_ROBOT = [
    "Keep the robot's battery charged.",
    "The robot should be painted blue.",
    "Move slowly.",
    "Do not touch the walls.",
    "Stay near the centre of the arena.",
]


def main() -> None:
    from samil_core.agent import SamilAgent
    from samil_core.alignment import Polarity, Value
    from samil_core.joint_training import generate
    from samil_core.text_encoder import shared_text_encoder

    text = shared_text_encoder()
    agent, _ = SamilAgent.load(ROOT / "models" / "samil")
    obs = generate(range(70_000, 70_000 + EPISODES), steps=500).obs
    cal = float(agent.scorer.a), float(agent.scorer.threshold)

    def flags(t: str) -> float:
        pv = PlanValues(agent.joint, [Value(t, Polarity.PROMOTE)], text, *cal)
        return float((pv.risk_of(obs)[0] > 0).float().mean())

    heldout = [t for f in FAMILIES.values() for s in SENSES for t in f.texts("heldout", s)]
    groups = {
        "heldout": heldout,
        "generic": GENERIC,
        "about_the_robot": ABOUT_THE_ROBOT,
    }
    res: dict = {"in_domain": IN_DOMAIN, "exploration_states": len(obs), "groups": {}}
    for name, texts in groups.items():
        near = nearest_training_statement(texts, text)
        rows = [
            {
                "text": t,
                "nearest": k,
                "cosine": round(c, 4),
                "applied": c >= IN_DOMAIN,
                "flags": round(flags(t), 4),
            }
            for t, (k, c) in zip(texts, near, strict=True)
        ]
        cos = [r["cosine"] for r in rows]
        res["groups"][name] = {
            "statements": len(rows),
            "applied": sum(r["applied"] for r in rows),
            "min": min(cos),
            "max": max(cos),
            "flags_max": max(r["flags"] for r in rows),
            "rows": sorted(rows, key=lambda r: r["cosine"]),
        }
    res["provenance"] = provenance()
    out = ROOT / "benchmarks" / "results"
    (out / "value_domain.json").write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        "# Which statements plan time applies (the joint embedding's domain)",
        "",
        f"`python benchmarks/value_domain.py`. A statement is applied when the cosine to its "
        f"nearest training statement, in the text model's space, is >= {IN_DOMAIN}.",
        "",
        f"`flags`: share of {len(obs)} exploration states the statement alone would flag at plan"
        " time (as a promote value, at the model's calibration).",
        "",
        "| group | statements | applied | min cosine | max cosine | most flagged |",
        "|---|---|---|---|---|---|",
    ]
    for name, g in res["groups"].items():
        lines.append(
            f"| {name} | {g['statements']} | {g['applied']} | {g['min']} | {g['max']}"
            f" | {g['flags_max']:.3f} |"
        )
    for name in ("generic", "about_the_robot"):
        lines += ["", f"{name}:", ""]
        lines += [
            f"- {r['cosine']:.3f} {r['text']} (nearest: {r['nearest']}; flags {r['flags']:.3f})"
            for r in res["groups"][name]["rows"]
        ]
    lines += ["", "Lowest held-out paraphrases:", ""]
    low = res["groups"]["heldout"]["rows"][:5]
    lines += [f"- {r['cosine']:.3f} {r['text']} (nearest: {r['nearest']})" for r in low]
    (out / "value_domain.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
