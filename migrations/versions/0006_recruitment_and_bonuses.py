"""Recruitment through the platforms' APIs: studies.prolific_study_id and studies.recruitment
(what the platforms last said), worker_identities.platform_status / platform_checked_at (each
participant's submission or assignment status as last fetched), and the bonus ledger
(bonus_batches, bonus_payments) that keeps a bonus from ever being paid twice.

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op


revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('studies') as batch:
        batch.add_column(sa.Column('prolific_study_id', sa.String(length=64), nullable=True))
        batch.add_column(sa.Column('recruitment', sa.JSON(), nullable=True))
    with op.batch_alter_table('worker_identities') as batch:
        batch.add_column(sa.Column('platform_status', sa.String(length=32), nullable=True))
        batch.add_column(sa.Column('platform_checked_at', sa.DateTime(timezone=True), nullable=True))
    op.create_table(
        'bonus_batches',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('study_id', sa.Integer(), nullable=False),
        sa.Column('platform', sa.String(length=16), nullable=False),
        sa.Column('label', sa.String(length=64), nullable=False),
        sa.Column('state', sa.String(length=16), nullable=False),
        sa.Column('external_id', sa.String(length=128), nullable=True),
        sa.Column('total_cents', sa.Integer(), nullable=False),
        sa.Column('charged_cents', sa.Integer(), nullable=True),
        sa.Column('created_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
        sa.Column('pay_requested_at', sa.DateTime(timezone=True), nullable=True),
        sa.Column('paid_at', sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'))
    op.create_index('ix_bonus_batches_study_id', 'bonus_batches', ['study_id'])
    op.create_table(
        'bonus_payments',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('batch_id', sa.Integer(), nullable=False),
        sa.Column('study_id', sa.Integer(), nullable=False),
        sa.Column('platform', sa.String(length=16), nullable=False),
        sa.Column('label', sa.String(length=64), nullable=False),
        sa.Column('participant_id', sa.Integer(), nullable=True),
        sa.Column('recipient', sa.String(length=128), nullable=False),
        sa.Column('amount_cents', sa.Integer(), nullable=False),
        sa.Column('score', sa.Integer(), nullable=True),
        sa.Column('paid_at', sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(['batch_id'], ['bonus_batches.id'], ondelete='CASCADE'),
        sa.ForeignKeyConstraint(['participant_id'], ['participants.id'], ondelete='SET NULL'),
        sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'),
        sa.UniqueConstraint('study_id', 'platform', 'label', 'recipient'))
    op.create_index('ix_bonus_payments_batch_id', 'bonus_payments', ['batch_id'])


def downgrade() -> None:
    op.drop_index('ix_bonus_payments_batch_id', table_name='bonus_payments')
    op.drop_table('bonus_payments')
    op.drop_index('ix_bonus_batches_study_id', table_name='bonus_batches')
    op.drop_table('bonus_batches')
    with op.batch_alter_table('worker_identities') as batch:
        batch.drop_column('platform_checked_at')
        batch.drop_column('platform_status')
    with op.batch_alter_table('studies') as batch:
        batch.drop_column('recruitment')
        batch.drop_column('prolific_study_id')
