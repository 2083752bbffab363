"""trials.reissued_at: when a trial was first issued again before its stop (a reload in the
middle of the video). The page then resumes the video at the server's clock, and a stop after it
is scored from that clock alone, without the grace for the first video start: a reload cannot buy
the grace a second time (app.participant.trials.grace_for).

Revision ID: 0007
Revises: 0006
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('trials') as batch:
        batch.add_column(sa.Column('reissued_at', sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('trials') as batch:
        batch.drop_column('reissued_at')
