"""Alembic migrations: a database made by the previous release's schema (``create_all`` of
``app/db.py`` at d4b1e65, before migrations) is upgraded in place at start-up, its values and
jobs intact; a new database gets the same schema as the ORM."""

from __future__ import annotations

import subprocess
import sys
import types

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from app import crud
from app.bootstrap import prepare
from app.db import Base, Database, SessionRow, alembic_config
from app.settings import Settings
from tests.conftest import REPO

PREVIOUS_RELEASE = "d4b1e65"
HEAD = "0004"


def previous_schema():
    """``app/db.py`` of the previous release as a module (its ORM and metadata)."""
    src = subprocess.run(
        ["git", "-C", str(REPO), "show", f"{PREVIOUS_RELEASE}:app/db.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    mod = types.ModuleType("samil_db_previous")
    sys.modules[mod.__name__] = mod  # the ORM resolves its annotations through sys.modules
    exec(compile(src, "app/db.py@" + PREVIOUS_RELEASE, "exec"), mod.__dict__)
    return mod


def test_previous_release_database_is_upgraded_in_place(tmp_path, db_url):
    url = db_url or f"sqlite:///{tmp_path / 'samil.db'}"
    old = previous_schema()
    engine = create_engine(url)
    old.Base.metadata.create_all(engine)
    with old.sessionmaker(engine)() as s:
        s.add(old.ValueSetRow(name="default", description="seeded"))
        s.add(old.ValueSetRow(name="mine", description="kept", a=3.5, threshold=0.25))
        s.flush()
        s.add(
            old.ValueRow(id="v1", value_set="mine", text="The robot is gentle.", polarity="promote")
        )
        s.add(old.JobRow(id="j1", kind="evaluate", status="succeeded", config={"episodes": 2},
                         metrics={"return_mean": 11.24}, attempts=1))  # fmt: skip
        s.add(old.JobRow(id="j2", kind="train", status="queued", config={"preset": "quick"}))
        s.add(old.ModelRow(id="mine", path="/x", name="mine", source="registered", active=True))
        s.commit()
    engine.dispose()
    assert "alembic_version" not in inspect(create_engine(url)).get_table_names()

    db = prepare(Settings(data_dir=tmp_path, database_url=url))  # what every process runs
    assert db.revision() == HEAD
    with db.session() as s:
        assert crud.get_value_set(s, "mine").a == 3.5
        assert [v.text for v in crud.values_of(s, "mine")] == ["The robot is gentle."]
        j1, j2 = crud.get_job(s, "j1"), crud.get_job(s, "j2")
        assert (j1.status, j1.metrics, j1.attempts) == ("succeeded", {"return_mean": 11.24}, 1)
        assert (j2.status, j2.config) == ("queued", {"preset": "quick"})
        assert crud.active_model(s).id == "mine"  # the activated model stays active
        assert s.query(SessionRow).count() == 0  # the new table is there
        crud.register_model(s, "distill-12345678", tmp_path, "job:" + "f" * 32, {})  # 0003
    with db.engine.connect() as conn:  # the upgraded schema is exactly the ORM's
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    prepare(Settings(data_dir=tmp_path, database_url=url))  # again: nothing to do
    db.dispose()


def test_new_database_matches_the_orm(tmp_path, db_url):
    db = Database(db_url or f"sqlite:///{tmp_path / 'new.db'}")
    with db.exclusive():
        db.init()
    with db.engine.connect() as conn:
        diff = compare_metadata(
            MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
        )
    assert diff == [] and db.revision() == HEAD
    db.dispose()


def test_a_session_in_flight_survives_the_last_act_migration(tmp_path, db_url):
    """0003 -> 0004 (``sessions.last_act``) under a live session: its state is kept and its
    next step stores the answer that a retry of that step gets."""
    url = db_url or f"sqlite:///{tmp_path / 'samil.db'}"
    engine = create_engine(url)
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), "0003")
        conn.execute(
            text(
                "INSERT INTO sessions (id, value_set, mode, simulations, seed, planner, memory,"
                " steps, episode_return, episode_cost, version, created, updated, expires)"
                " VALUES ('s1', 'default', 'auto', NULL, 3, '{}', '{\"seed\": 3}', 7, 1.5,"
                " 0.0, 7, '2026-12-16 00:00:00', '2026-12-16 00:00:00', '2099-01-01 00:00:00')"
            )
        )
    engine.dispose()
    db = prepare(Settings(data_dir=tmp_path, database_url=url))
    assert db.revision() == HEAD
    with db.session() as s:
        row = crud.get_session(s, "s1")
        assert (row.steps, row.episode_return, row.memory, row.last_act) == (
            7,
            1.5,
            {"seed": 3},
            None,
        )
        answer = {"action": [0.0, 0.0], "step": 8, "replayed": True}
        assert crud.save_step(s, row, {"seed": 3}, 0.5, 0.0, 60.0, answer)
    with db.session() as s:
        row = crud.get_session(s, "s1")
        assert (row.steps, row.episode_return, row.last_act) == (8, 2.0, answer)
    db.dispose()
