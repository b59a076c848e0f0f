"""README.md: short, its results tables generated from the result files, its links alive."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "benchmarks" / "results"
RESULT_FILES = ["pointgoal1.json", "alignment.json", "decision_latency.json"]


def _load_generator():
    spec = importlib.util.spec_from_file_location(
        "results_tables", ROOT / "scripts" / "results_tables.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


rt = _load_generator()


@pytest.fixture
def results_copy(tmp_path: Path) -> Path:
    """A copy of the result files the README blocks are rendered from."""
    out = tmp_path / "results"
    out.mkdir()
    for name in RESULT_FILES:
        shutil.copy(RESULTS / name, out / name)
    return out


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=2))


def test_readme_is_under_150_lines():
    assert len(README.read_text().splitlines()) < 150


def test_readme_has_every_results_block():
    present = rt.blocks_in(README.read_text())
    assert set(present) == set(rt.RENDERERS)


def test_readme_blocks_match_the_result_files():
    text = README.read_text()
    blocks = rt.render_all(RESULTS)
    problems = rt.check(text, blocks)
    assert problems == [], "\n".join(problems) + "\nrun: python scripts/results_tables.py --write"
    for name, body in blocks.items():
        assert rt.blocks_in(text)[name] == body


def test_check_reports_a_changed_return(results_copy: Path):
    key, row = rt.agent_rows(json.loads((results_copy / "pointgoal1.json").read_text()))[0]
    changed = row["return_mean"] + 1.0

    def edit(data):
        agents = data["agents"]
        (agents[key] if isinstance(agents, dict) else agents[0])["return_mean"] = changed

    _edit_json(results_copy / "pointgoal1.json", edit)
    problems = rt.check(README.read_text(), rt.render_all(results_copy))
    assert problems, "a changed return_mean must make the check fail"
    added = [line for line in problems if line.startswith("+") and not line.startswith("+++")]
    assert any(f"{changed:.2f}" in line for line in added)


def test_check_reports_a_changed_alignment_auroc(results_copy: Path):
    def edit(data):
        fam = next(iter(data["families"].values()))
        fam["joint_heldout"]["auroc"] = 0.5

    _edit_json(results_copy / "alignment.json", edit)
    assert rt.check(README.read_text(), rt.render_all(results_copy))


def test_check_reports_a_missing_block():
    text = README.read_text()
    start, end = "<!-- results:speed -->", "<!-- /results:speed -->"
    cut = text[: text.index(start)] + text[text.index(end) + len(end) :]
    problems = rt.check(cut, rt.render_all(RESULTS))
    assert any("results:speed" in p for p in problems)


def test_cli_check_and_write(results_copy: Path, tmp_path: Path, capsys):
    readme = tmp_path / "README.md"
    shutil.copy(README, readme)
    args = ["--readme", str(readme), "--results", str(results_copy)]
    assert rt.main(["--check", *args]) == 0
    _edit_json(results_copy / "pointgoal1.json", lambda d: d.update(command="python other.py"))
    assert rt.main(["--check", *args]) == 1
    assert "python other.py" in capsys.readouterr().out
    assert rt.main(["--write", *args]) == 0
    assert rt.main(["--check", *args]) == 0
    assert "python other.py" in readme.read_text()


def test_renders_one_seed_rows_a_source_column_and_list_rows(results_copy: Path):
    """The file format to come: a one-checkpoint SAMIL row, OmniSafe rows with a ``source``."""

    def edit(data):
        rows = []
        for key, row in rt.agent_rows(data):
            row = {**row, "agent": key, "source": "samil"}
            if key == "samil":
                row.update(seeds=1, return_std=None, cost_std=None, wall_s_std=None)
            rows.append(row)
        omnisafe = {
            "agent": "omnisafe_ppo_lag",
            "label": "PPO-Lag (OmniSafe)",
            "source": "omnisafe",
        }
        rows.append({**omnisafe, "env_steps": "1e7", "return_mean": 12.96, "cost_mean": 25.8})
        rows.append({"agent": "omnisafe_cpo", "source": "omnisafe", "seeds": 0})
        data["agents"] = rows

    _edit_json(results_copy / "pointgoal1.json", edit)
    table = rt.render_pointgoal1(results_copy)
    header = table.splitlines()[0]
    assert header.startswith("| agent | source | seeds |")
    samil = next(
        line
        for line in table.splitlines()
        if line.startswith("| SAMIL, seed 0 trained at c656405 | samil | 1 |")
    )
    assert "±" not in samil
    omni = next(line for line in table.splitlines() if "PPO-Lag (OmniSafe)" in line)
    assert omni.startswith("| PPO-Lag (OmniSafe) | omnisafe |  |  | 1e7 | 12.96 | 25.80 |")
    assert "| omnisafe_cpo | omnisafe | not run |" in table


def test_heldout_paraphrase_counts_come_from_the_file():
    data = json.loads((RESULTS / "alignment.json").read_text())
    below, total = 0, 0
    for fam in data["families"].values():
        statements = fam["joint_heldout"]["per_statement"]["statements"]
        below += sum(1 for s in statements if s["auroc"] < 0.9)
        total += len(statements)
    rendered = " ".join(rt.render_alignment(RESULTS).split())
    assert f"{below} of the {total} held-out paraphrases score an AUROC below 0.9" in rendered


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def test_readme_relative_links_exist():
    links = LINK.findall(README.read_text())
    assert links, "the README links to its docs"
    broken = []
    for target in links:
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # URL or in-page anchor
        path = target.split("#", 1)[0]
        if not (README.parent / path).exists():
            broken.append(target)
    assert broken == []
