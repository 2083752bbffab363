"""answers.confidence_moved: whether the participant moved the confidence slider before submitting
(a study may require it; stored either way; NULL for answers stored before this column).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('answers') as batch:
        batch.add_column(sa.Column('confidence_moved', sa.Boolean(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('answers') as batch:
        batch.drop_column('confidence_moved')
