"""researcher_sessions: server-side researcher sign-ins, so that signing out and changing the
researcher token revoke them.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('researcher_sessions',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('token_fingerprint', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.Column('expires_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('token_hash')
    )
    op.create_index(op.f('ix_researcher_sessions_expires_at'), 'researcher_sessions',
                    ['expires_at'], unique=False)


def downgrade() -> None:
    op.drop_index(op.f('ix_researcher_sessions_expires_at'), table_name='researcher_sessions')
    op.drop_table('researcher_sessions')
