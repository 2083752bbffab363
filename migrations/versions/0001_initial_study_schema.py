"""Initial study schema: studies, conditions, stimuli, participants, worker identities, trials, answers.

Revision ID: 0001
Revises:
Create Date: 2026-12-13 22:08:06.184154
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('studies',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('slug', sa.String(length=64), nullable=False),
    sa.Column('title', sa.String(length=200), nullable=False),
    sa.Column('definition', sa.JSON(), nullable=False),
    sa.Column('manifest_path', sa.Text(), nullable=False),
    sa.Column('is_open', sa.Boolean(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('slug')
    )
    op.create_table('conditions',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('algorithm', sa.String(length=64), nullable=False),
    sa.Column('position', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('study_id', 'algorithm')
    )
    op.create_table('participants',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('public_id', sa.String(length=32), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('condition_id', sa.Integer(), nullable=True),
    sa.Column('platform', sa.String(length=16), nullable=False),
    sa.Column('mode', sa.String(length=16), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('session_token_hash', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.Column('last_seen_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.Column('consented_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('consent_version', sa.String(length=64), nullable=True),
    sa.Column('assigned_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('comprehension_attempts', sa.Integer(), nullable=False),
    sa.Column('comprehension_passed_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('trials_finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('completed_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('withdrawn_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('completion_code', sa.String(length=64), nullable=True),
    sa.Column('questionnaire', sa.JSON(), nullable=True),
    sa.ForeignKeyConstraint(['condition_id'], ['conditions.id'], ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('public_id'),
    sa.UniqueConstraint('session_token_hash'),
    sa.UniqueConstraint('study_id', 'completion_code')
    )
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.create_index('ix_participants_study_condition_status', ['study_id', 'condition_id', 'status'], unique=False)

    op.create_table('stimuli',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('condition_id', sa.Integer(), nullable=False),
    sa.Column('stimulus_key', sa.String(length=64), nullable=False),
    sa.Column('role', sa.String(length=8), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('leader_label', sa.Integer(), nullable=False),
    sa.Column('labels', sa.JSON(), nullable=False),
    sa.Column('n_agents', sa.Integer(), nullable=False),
    sa.Column('seed', sa.Integer(), nullable=True),
    sa.Column('success', sa.Boolean(), nullable=True),
    sa.Column('question_token', sa.String(length=64), nullable=False),
    sa.Column('review_token', sa.String(length=64), nullable=False),
    sa.Column('poster_token', sa.String(length=64), nullable=False),
    sa.Column('formats', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['condition_id'], ['conditions.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('study_id', 'poster_token'),
    sa.UniqueConstraint('study_id', 'question_token'),
    sa.UniqueConstraint('study_id', 'review_token'),
    sa.UniqueConstraint('study_id', 'stimulus_key')
    )
    with op.batch_alter_table('stimuli', schema=None) as batch_op:
        batch_op.create_index('ix_stimuli_condition_role', ['condition_id', 'role', 'index'], unique=False)

    op.create_table('trials',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('token', sa.String(length=32), nullable=False),
    sa.Column('participant_id', sa.Integer(), nullable=False),
    sa.Column('stimulus_id', sa.Integer(), nullable=False),
    sa.Column('position', sa.Integer(), nullable=False),
    sa.Column('is_demo', sa.Boolean(), nullable=False),
    sa.Column('issued_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('issue_count', sa.Integer(), nullable=False),
    sa.Column('stopped_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('stop_video_time', sa.Float(), nullable=True),
    sa.Column('stop_client_ms', sa.Float(), nullable=True),
    sa.ForeignKeyConstraint(['participant_id'], ['participants.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['stimulus_id'], ['stimuli.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('participant_id', 'position'),
    sa.UniqueConstraint('token')
    )
    op.create_table('worker_identities',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('participant_id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('platform', sa.String(length=16), nullable=False),
    sa.Column('worker_id', sa.String(length=128), nullable=False),
    sa.Column('assignment_id', sa.String(length=128), nullable=True),
    sa.Column('hit_id', sa.String(length=128), nullable=True),
    sa.Column('turk_submit_to', sa.String(length=512), nullable=True),
    sa.Column('prolific_study_id', sa.String(length=128), nullable=True),
    sa.Column('prolific_session_id', sa.String(length=128), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.ForeignKeyConstraint(['participant_id'], ['participants.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('participant_id'),
    sa.UniqueConstraint('study_id', 'platform', 'worker_id')
    )
    op.create_table('answers',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('trial_id', sa.Integer(), nullable=False),
    sa.Column('participant_id', sa.Integer(), nullable=False),
    sa.Column('idempotency_key', sa.String(length=64), nullable=False),
    sa.Column('is_demo', sa.Boolean(), nullable=False),
    sa.Column('choice_label', sa.Integer(), nullable=False),
    sa.Column('leader_label', sa.Integer(), nullable=False),
    sa.Column('correct', sa.Boolean(), nullable=False),
    sa.Column('confidence', sa.Integer(), nullable=False),
    sa.Column('score', sa.Integer(), nullable=False),
    sa.Column('received_at', sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    sa.Column('server_stop_elapsed_ms', sa.Float(), nullable=True),
    sa.Column('server_elapsed_ms', sa.Float(), nullable=False),
    sa.Column('reported_video_time', sa.Float(), nullable=True),
    sa.Column('reported_time_left', sa.Float(), nullable=False),
    sa.Column('time_left_used', sa.Float(), nullable=False),
    sa.Column('clamped', sa.Boolean(), nullable=False),
    sa.Column('too_fast', sa.Boolean(), nullable=False),
    sa.Column('client_loaded_ms', sa.Float(), nullable=True),
    sa.Column('client_play_ms', sa.Float(), nullable=True),
    sa.Column('client_space_ms', sa.Float(), nullable=True),
    sa.Column('client_click_ms', sa.Float(), nullable=True),
    sa.Column('client_submit_ms', sa.Float(), nullable=True),
    sa.Column('space_to_click_ms', sa.Float(), nullable=True),
    sa.Column('replays', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['participant_id'], ['participants.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['trial_id'], ['trials.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('participant_id', 'idempotency_key'),
    sa.UniqueConstraint('trial_id')
    )
    with op.batch_alter_table('answers', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_answers_participant_id'), ['participant_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('answers', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_answers_participant_id'))

    op.drop_table('answers')
    op.drop_table('worker_identities')
    op.drop_table('trials')
    with op.batch_alter_table('stimuli', schema=None) as batch_op:
        batch_op.drop_index('ix_stimuli_condition_role')

    op.drop_table('stimuli')
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.drop_index('ix_participants_study_condition_status')

    op.drop_table('participants')
    op.drop_table('conditions')
    op.drop_table('studies')
