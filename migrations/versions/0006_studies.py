"""studies and their case results (idempotent by (study_id, case_index))

Revision ID: 0006
Revises: 0007
Create Date: 2026-12-16 06:50:12
"""
import sqlalchemy as sa
from alembic import op


revision = '0006'
down_revision = '0007'   # brief: '0002'; chained after main's head since then (one head)
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('studies',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('spec', sa.JSON(), nullable=False),
    sa.Column('request', sa.JSON(), nullable=False),
    sa.Column('n_cases', sa.Integer(), nullable=False),
    sa.Column('n_done', sa.Integer(), nullable=False),
    sa.Column('n_failed', sa.Integer(), nullable=False),
    sa.Column('n_tripped', sa.Integer(), nullable=False),
    sa.Column('cases_per_s', sa.Float(), nullable=True),
    sa.Column('runner', sa.String(length=100), nullable=True),
    sa.Column('runner_token_id', sa.Integer(), nullable=True),
    sa.Column('claims', sa.Integer(), nullable=False),
    sa.Column('created_by', sa.Integer(), nullable=True),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('started_at', sa.DateTime(), nullable=True),
    sa.Column('finished_at', sa.DateTime(), nullable=True),
    sa.Column('last_heartbeat', sa.DateTime(), nullable=True),
    sa.Column('reason', sa.String(length=500), nullable=True),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_studies'))
    )
    with op.batch_alter_table('studies', schema=None) as batch_op:
        batch_op.create_index('ix_studies_queue', ['state', 'id'], unique=False)

    op.create_table('study_cases',
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('case_index', sa.Integer(), autoincrement=False, nullable=False),
    sa.Column('group_index', sa.Integer(), nullable=False),
    sa.Column('sample_index', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('reason', sa.String(length=500), nullable=True),
    sa.Column('j1', sa.Float(), nullable=True),
    sa.Column('j2', sa.Float(), nullable=True),
    sa.Column('j3', sa.Float(), nullable=True),
    sa.Column('j4', sa.Float(), nullable=True),
    sa.Column('j5', sa.Float(), nullable=True),
    sa.Column('j6', sa.Float(), nullable=True),
    sa.Column('tracking_delay_ms', sa.Float(), nullable=True),
    sa.Column('tracking_rms_pct', sa.Float(), nullable=True),
    sa.Column('tracking_peak_pct', sa.Float(), nullable=True),
    sa.Column('stroke_m', sa.Float(), nullable=True),
    sa.Column('force_n', sa.Float(), nullable=True),
    sa.Column('velocity_mps', sa.Float(), nullable=True),
    sa.Column('voltage_max', sa.Float(), nullable=True),
    sa.Column('drift_m', sa.Float(), nullable=True),
    sa.Column('uncontrolled_peak_acc', sa.Float(), nullable=True),
    sa.Column('uncontrolled_rms_acc', sa.Float(), nullable=True),
    sa.Column('varied', sa.JSON(), nullable=False),
    sa.Column('params', sa.JSON(), nullable=True),
    sa.Column('violations', sa.JSON(), nullable=True),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], name=op.f('fk_study_cases_study_id_studies'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('study_id', 'case_index', name=op.f('pk_study_cases'))
    )
    with op.batch_alter_table('study_cases', schema=None) as batch_op:
        batch_op.create_index('ix_study_cases_group', ['study_id', 'group_index'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('study_cases', schema=None) as batch_op:
        batch_op.drop_index('ix_study_cases_group')

    op.drop_table('study_cases')
    with op.batch_alter_table('studies', schema=None) as batch_op:
        batch_op.drop_index('ix_studies_queue')

    op.drop_table('studies')
