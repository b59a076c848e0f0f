"""``models.source`` holds ``job:<32-character id>``: 64 characters, not 32 (PostgreSQL refused
every model a job registered; SQLite does not enforce lengths).

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("models") as batch:
        batch.alter_column("source", type_=sa.String(64), existing_type=sa.String(32))


def downgrade() -> None:
    with op.batch_alter_table("models") as batch:
        batch.alter_column("source", type_=sa.String(32), existing_type=sa.String(64))
