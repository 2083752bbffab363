"""Within-subject designs: participants.order_row (the counterbalancing row a within-subjects
participant's blocks follow; NULL between subjects) and trials.block (0 practice, 1..k the scored
blocks; every scored trial stored before this column is in block 1, the one block of a
between-subjects study).

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('participants') as batch:
        batch.add_column(sa.Column('order_row', sa.Integer(), nullable=True))
    with op.batch_alter_table('trials') as batch:
        batch.add_column(sa.Column('block', sa.Integer(), nullable=False, server_default='0'))
    trials = sa.table('trials', sa.column('block', sa.Integer()), sa.column('is_demo', sa.Boolean()))
    op.execute(trials.update().where(trials.c.is_demo == sa.false()).values(block=1))


def downgrade() -> None:
    with op.batch_alter_table('trials') as batch:
        batch.drop_column('block')
    with op.batch_alter_table('participants') as batch:
        batch.drop_column('order_row')
