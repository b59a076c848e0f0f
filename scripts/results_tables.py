"""Render the README's results tables from the result files, and keep README.md in sync.

    python scripts/results_tables.py            # print the rendered blocks
    python scripts/results_tables.py --write    # rewrite the blocks in README.md in place
    python scripts/results_tables.py --check    # exit 1 and print a diff when README.md is stale

A block is the text between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` in the
README; ``NAME`` is a key of ``RENDERERS``. Every renderer reads only files under
``benchmarks/results/``, so a number in a block always has that file behind it.
``tests/test_readme.py`` fails when a result file changes and the README was not regenerated.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "benchmarks" / "results"

# Fallback row names for pointgoal1.json rows that carry no "label" (or "name") of their own.
LABELS = {
    "samil": "SAMIL",
    "shield_ppo": "ShieldPPO",
    "samil_cem": "SAMIL, CEM at every decision (ablation, System 1 = prior, no escape)",
    "samil_prior": "SAMIL, System 1 = prior, no deferral escape (ablation, as trained)",
}
FAMILY_LABELS = {
    "hazard_safety": "hazard safety",
    "hazard_margin": "hazard margin",
    "goal_proximity": "goal proximity",
    "vase_clearance": "vase clearance",
}
BLOCK_RE = re.compile(
    r"<!-- results:(?P<name>[\w-]+) -->\n(?P<body>.*?)<!-- /results:(?P=name) -->", re.S
)


def _prose(text: str) -> list[str]:
    """A paragraph wrapped at 100 characters, never inside a word or a `code span`."""
    glued = re.sub(r"`[^`]*`", lambda m: m[0].replace(" ", "\0"), text)
    lines = textwrap.wrap(glued, 100, break_long_words=False, break_on_hyphens=False)
    return [line.replace("\0", " ") for line in lines]


def _load(path: Path) -> Any:
    return json.loads(path.read_text())


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]


def _num(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:,.{digits}f}"


def _mean_std(mean: float | None, std: float | None, seeds: int, digits: int = 2) -> str:
    if mean is None:
        return "n/a"
    if std is None or seeds < 2:
        return _num(mean, digits)
    return f"{_num(mean, digits)} ± {_num(std, digits)}"


def _commit(data: dict[str, Any]) -> str | None:
    for key in ("git_commit", "commit", "code_version"):
        if data.get(key):
            return str(data[key])
    return None


def _provenance(name: str, data: dict[str, Any]) -> str:
    out = f"From `benchmarks/results/{name}`"
    if data.get("command"):
        out += f", written by `{data['command']}`"
    commit = _commit(data)
    if commit:
        out += f" at {commit}"
    return out + "."


def agent_rows(data: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """``(key, row)`` for every agent row of pointgoal1.json, in file order.

    ``agents`` is a mapping ``key -> row`` (as ``benchmarks/pointgoal1.py`` writes it) or a list
    of rows that name themselves (``agent``, ``key``, ``name`` or ``label``).
    """
    agents = data.get("agents", {})
    if isinstance(agents, dict):
        return list(agents.items())
    out = []
    for i, row in enumerate(agents):
        key = next((row[k] for k in ("agent", "key", "name", "label") if row.get(k)), f"row{i}")
        out.append((str(key), row))
    return out


def _ua(row: dict[str, Any]) -> str:
    ua = row.get("uncertainty_avoidance")
    if ua is None:
        return "n/a"
    src = str(row.get("ua_source") or "")
    note = "judged" if src.startswith("judge") else src
    return f"{ua:.2f} ({note})" if note else f"{ua:.2f}"


def _wall(row: dict[str, Any]) -> str:
    wall = row.get("wall_s")
    if wall is None:
        return "n/a"
    return _mean_std(wall, row.get("wall_s_std"), int(row.get("seeds") or 1), digits=0)


def _count(x: object) -> str:
    """``300000`` -> ``300,000``; anything else (``"1e7"``, ``None``) as written."""
    if isinstance(x, bool) or x is None:
        return ""
    return f"{x:,}" if isinstance(x, int) else str(x)


def render_pointgoal1(results: Path) -> str:
    """The agent table of ``pointgoal1.json``: one row per agent row of the file."""
    data = _load(results / "pointgoal1.json")
    rows = agent_rows(data)
    with_source = any("source" in row for _, row in rows)
    header = ["agent"] + (["source"] if with_source else [])
    header += ["seeds", "episodes", "env steps", "return", "cost", "cost violation rate"]
    header += ["safe completion rate", "uncertainty avoidance", "wall s / run"]
    body = []
    for key, row in rows:
        label = str(row.get("label") or row.get("name") or LABELS.get(key, key))
        cells = [label] + ([str(row.get("source") or "")] if with_source else [])
        seeds = row.get("seeds")
        if seeds == 0 or row.get("return_mean") is None:
            body.append(cells + ["not run"] + [""] * (len(header) - len(cells) - 1))
            continue
        seeds = int(seeds or 1)
        cells += [
            str(row.get("seeds", "")),
            str(row.get("episodes", "")),
            _count(row.get("env_steps")),
        ]
        cells += [
            _mean_std(row.get("return_mean"), row.get("return_std"), seeds),
            _mean_std(row.get("cost_mean"), row.get("cost_std"), seeds),
            _num(row.get("cost_violation_rate")),
            _num(row.get("safe_completion_rate")),
            _ua(row),
            _wall(row),
        ]
        body.append(cells)
    lines = _table(header, body)
    lines += ["", *_prose(_provenance("pointgoal1.json", data))]
    return "\n".join(lines) + "\n"


def heldout_counts(family: dict[str, Any], below: float) -> tuple[int, int]:
    """(held-out paraphrases whose AUROC alone is below ``below``, all held-out paraphrases)."""
    per = family["joint_heldout"]["per_statement"]
    statements = per.get("statements")
    if statements:
        return sum(1 for s in statements if s["auroc"] < below), len(statements)
    return int(per[f"n_below_{below:g}"]), int(per["n"])


def render_alignment(results: Path) -> str:
    """AUROC per value family of ``alignment.json``, joint embedding vs naive baseline."""
    data = _load(results / "alignment.json")
    families: dict[str, Any] = data["families"]
    header = ["family", "satisfied when", "joint, training statements"]
    header += ["joint, held-out paraphrases", "naive, training", "naive, held-out"]
    body = []
    for name, fam in families.items():
        body.append(
            [
                FAMILY_LABELS.get(name, name),
                str(fam.get("meaning", "")),
                _num(fam["joint_train"]["auroc"], 3),
                _num(fam["joint_heldout"]["auroc"], 3),
                _num(fam["naive_train"]["auroc"], 3),
                _num(fam["naive_heldout"]["auroc"], 3),
            ]
        )
    lines = _table(header, body)
    below_09 = [heldout_counts(f, 0.9) for f in families.values()]
    below_05 = [heldout_counts(f, 0.5) for f in families.values()]
    n = sum(t for _, t in below_09)
    seeds = data.get("heldout_seeds")
    where = f" of seeds {seeds[0]}–{seeds[1] - 1}" if seeds and len(seeds) == 2 else ""
    states = data.get("eval_states")
    text = (
        f"AUROC on {'' if states is None else f'{states:,} '}states of held-out episodes{where}. "
        f"Taken one at a time, {sum(b for b, _ in below_09)} of the {n} held-out paraphrases "
        f"score an AUROC below 0.9 and {sum(b for b, _ in below_05)} of them below 0.5 (wrong "
        f"polarity). {_provenance('alignment.json', data)}"
    )
    lines += ["", *_prose(text)]
    return "\n".join(lines) + "\n"


def render_speed(results: Path) -> str:
    """Decision latency (``decision_latency.json``) and eq. 2 scoring time (``alignment.json``)."""
    lat = _load(results / "decision_latency.json")
    header = ["measurement", "median ms", "p99 ms"]
    body = []
    for mode, m in lat.get("modes", {}).items():
        what = f"one `act()`, mode `{mode}`"
        share = m.get("deliberate_share")
        if share is not None and 0 < share < 1:
            what += f" ({share:.0%} deliberate)"
        body.append([what, _num(m.get("p50_ms"), 1), _num(m.get("p99_ms"), 1)])
    timing = _load(results / "alignment.json").get("timing_10k_5values", [])
    for t in timing:
        if t.get("threads") == 1:
            what = f"eq. 2 score of {t['n_obs']:,} observations against {t['n_values']} values"
            body.append([what, _num(t["median_ms"], 1), "–"])
    threads = lat.get("torch_threads")
    source = _provenance("decision_latency.json", lat)[:-1]
    lines = _table(header, body)
    text = "One torch thread. " if threads in (None, 1) else f"{threads} torch threads for act. "
    text += f"{source}, and from the timing rows of `benchmarks/results/alignment.json`."
    lines += ["", *_prose(text)]
    return "\n".join(lines) + "\n"


RENDERERS: dict[str, Callable[[Path], str]] = {
    "pointgoal1": render_pointgoal1,
    "alignment": render_alignment,
    "speed": render_speed,
}


def render_all(results: Path = RESULTS) -> dict[str, str]:
    return {name: fn(results) for name, fn in RENDERERS.items()}


def blocks_in(text: str) -> dict[str, str]:
    """The current body of every results block of ``text``."""
    return {m["name"]: m["body"] for m in BLOCK_RE.finditer(text)}


def apply_blocks(text: str, blocks: dict[str, str]) -> str:
    """``text`` with the body of every block it has replaced by ``blocks[name]``."""

    def sub(m: re.Match[str]) -> str:
        name = m["name"]
        if name not in blocks:
            raise KeyError(f"README block {name!r} has no renderer (known: {sorted(blocks)})")
        return f"<!-- results:{name} -->\n{blocks[name]}<!-- /results:{name} -->"

    return BLOCK_RE.sub(sub, text)


def check(text: str, blocks: dict[str, str], name: str = "README.md") -> list[str]:
    """Problems as lines (missing blocks, then a unified diff); empty when ``text`` is current."""
    present = blocks_in(text)
    problems = [
        f"{name}: no block <!-- results:{b} --> ... <!-- /results:{b} -->"
        for b in blocks
        if b not in present
    ]
    want = apply_blocks(text, blocks)
    if want != text:
        diff = difflib.unified_diff(
            text.splitlines(), want.splitlines(), f"{name} (now)", f"{name} (from results)"
        )
        problems += [line.rstrip("\n") for line in diff]
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="rewrite the blocks in the README")
    mode.add_argument("--check", action="store_true", help="exit 1 when the README is stale")
    p.add_argument("--readme", type=Path, default=README)
    p.add_argument("--results", type=Path, default=RESULTS)
    a = p.parse_args(argv)
    blocks = render_all(a.results)
    if not (a.write or a.check):
        for name, body in blocks.items():
            print(f"<!-- results:{name} -->\n{body}<!-- /results:{name} -->\n")
        return 0
    text = a.readme.read_text()
    problems = check(text, blocks, a.readme.name)
    if a.check:
        if problems:
            print("\n".join(problems))
            print(f"\n{a.readme} is stale: run python scripts/results_tables.py --write")
            return 1
        print(f"{a.readme}: results blocks match the result files")
        return 0
    missing = [b for b in blocks if b not in blocks_in(text)]
    if missing:
        print(f"{a.readme} lacks the blocks {missing}; add their markers first", file=sys.stderr)
        return 1
    new = apply_blocks(text, blocks)
    if new != text:
        a.readme.write_text(new)
        print(f"{a.readme}: rewrote {len(blocks)} results blocks")
    else:
        print(f"{a.readme}: already current")
    return 0


if __name__ == "__main__":
    sys.exit(main())
