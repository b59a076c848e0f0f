"""Start-up shared by the API and the worker: data dir, migrations, defaults, model registry."""

from __future__ import annotations

import logging
from dataclasses import asdict

from app import crud
from app.db import Database
from app.settings import Settings

log = logging.getLogger("samil")
BUNDLED_ID = "bundled"


def prepare(settings: Settings) -> Database:
    """Create the data directory, migrate the schema, seed the ``default`` value set, register
    the bundled checkpoint (active unless another model was activated) and the bootstrap key.
    Processes starting together (``SAMIL_API_PROCESSES``, workers) do this one at a time."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    (settings.data_dir / "jobs").mkdir(exist_ok=True)
    (settings.data_dir / "models").mkdir(exist_ok=True)
    db = Database(settings.resolved_database_url)
    with db.exclusive(), db.session() as s:
        db.init()
        statements: list[dict] = []
        if (settings.model_dir / "manifest.json").is_file():
            from samil_core.checkpoint import read_manifest

            manifest = asdict(read_manifest(settings.model_dir))
            statements = manifest["values"].get("statements", [])
            crud.register_model(s, BUNDLED_ID, settings.model_dir.resolve(), "bundled", manifest)
        else:
            log.warning("no checkpoint at %s (SAMIL_MODEL_DIR)", settings.model_dir)
        crud.seed_defaults(s, statements)
        if crud.active_model(s) is None and s.get(crud.ModelRow, BUNDLED_ID) is not None:
            crud.set_active(s, BUNDLED_ID)
        if settings.api_key:
            crud.create_api_key(
                s, "bootstrap (SAMIL_API_KEY)", settings.api_key, ("read", "write", "admin")
            )
    return db
