"""runs made from a study's cases (their stored signals, or the case queued as a paced run)

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-21 09:50:00
"""
import sqlalchemy as sa
from alembic import op


revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('study_case_runs',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('case_index', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], name=op.f('fk_study_case_runs_run_id_runs'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], name=op.f('fk_study_case_runs_study_id_studies'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', name=op.f('pk_study_case_runs'))
    )
    with op.batch_alter_table('study_case_runs', schema=None) as batch_op:
        batch_op.create_index('ix_study_case_runs_case', ['study_id', 'case_index'], unique=False)


def downgrade() -> None:
    with op.batch_alter_table('study_case_runs', schema=None) as batch_op:
        batch_op.drop_index('ix_study_case_runs_case')
    op.drop_table('study_case_runs')
