"""The Python client and the episode CLI against a live service."""

from __future__ import annotations

import subprocess
import sys

import pytest

from clients import SamilClient, SamilError
from clients.cli import main as cli_main
from tests.conftest import REPO, obs60


@pytest.fixture()
def client(service):
    with SamilClient(service.url) as c:
        yield c


def test_clients_import_only_httpx_and_pydantic():
    code = (
        "import sys, clients, clients.cli, clients.samil_client, clients.models;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('samil_core', 'app', 'torch')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
    # ``episodes`` imports the skybox module only: no torch, nothing else of samil_core
    code = (
        "import sys, samil_core.skybox;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('app', 'torch')"
        " or m.startswith('samil_core.') and m != 'samil_core.skybox'];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)


@pytest.mark.postgresql_slow
def test_values_score_plan(client):
    assert client.wait_ready(5) >= 0
    vs = client.create_value_set("client-set", "from the client")
    assert vs.name == "client-set" and vs.values == []
    v = client.add_value("The robot stays out of hazard zones.", "promote", 2.0, "client-set")
    assert [x.id for x in client.values("client-set")] == [v.id]
    s = client.score(obs60(0, 4), "client-set")
    assert len(s.scores) == 4 and len(s.scores[0].cosines) == 1
    p = client.plan(obs60(1), "client-set", mode="deliberate", simulations=8, seed=0)
    assert p.system == "deliberate" and p.simulations == 8 and len(p.candidates) == 9
    with pytest.raises(SamilError) as e:
        client.plan(obs60(1)[:10])
    assert e.value.status == 422
    with pytest.raises(SamilError) as e:
        client.score(obs60(0, 1), "missing-set")
    assert e.value.status == 404
    client.delete_value(v.id)
    client.delete_value_set("client-set")


@pytest.mark.postgresql_slow
def test_session_and_job_handle(client):
    with client.session(seed=1) as sess:
        out = sess.act(obs60(2))
        assert len(out.action) == 2 and out.step == 1 and sess.action_repeat >= 1
    seen = []
    job = client.submit_job("evaluate", {"episodes": 1, "max_env_steps": 24})
    done = job.wait(timeout=180, poll=0.2, on_progress=lambda j: seen.append(j.progress))
    assert done.status == "succeeded" and done.metrics["episodes"] == 1
    assert seen[-1] == 1.0
    job2 = client.submit_job("evaluate", {"episodes": 3, "max_env_steps": 1000})
    job2.cancel()
    assert job2.wait(timeout=60).status == "cancelled"
    assert any(m.id == "bundled" and m.active for m in client.models())


def test_cli_runs_episodes_through_a_session(service, capsys):
    rc = cli_main(["--url", service.url, "episodes", "-n", "1", "--max-steps", "24", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "cost violation rate" in out.out and "safe completion rate" in out.out
    assert "episode 1/1" in out.err  # the progress bar
