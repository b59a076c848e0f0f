"""Alembic environment: runs on the connection that ``app.db.Database.init`` passes in
(``config.attributes["connection"]``), else on ``SAMIL_DATABASE_URL``. A schema change is a new
file in ``versions/`` (``script.py.mako`` is its template) and ORM columns in ``app/db.py``."""

from __future__ import annotations

from alembic import context

from app.db import Base, make_engine

config = context.config


def run(connection: object) -> None:
    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        render_as_batch=connection.dialect.name == "sqlite",  # ALTER TABLE via table copies
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    run(connection)
else:
    from app.settings import get_settings

    with make_engine(get_settings().resolved_database_url).begin() as conn:
        run(conn)
