"""lab queue state (armed / paused / held); per-rig two-person rule; run approvals

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-20 09:00:00
"""
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    queue = op.create_table('lab_queue',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('since', sa.DateTime(), nullable=False),
    sa.Column('by', sa.String(length=100), nullable=False),
    sa.Column('reason', sa.String(length=300), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_lab_queue'))
    )
    # the one row: a fresh lab is armed, as it behaved before the queue had a state
    op.bulk_insert(queue, [{'id': 1, 'state': 'armed', 'since': datetime.now(UTC).replace(tzinfo=None), 'by': 'migration 0005',
                            'reason': 'initial state'}])
    op.create_table('rig_settings',
    sa.Column('rig_name', sa.String(length=100), nullable=False),
    sa.Column('two_person', sa.Boolean(), nullable=False),
    sa.Column('updated_by', sa.String(length=100), nullable=False),
    sa.Column('updated_at', sa.DateTime(), nullable=False),
    sa.PrimaryKeyConstraint('rig_name', name=op.f('pk_rig_settings'))
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('approved_by', sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column('approved_at', sa.DateTime(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_column('approved_at')
        batch_op.drop_column('approved_by')
    op.drop_table('rig_settings')
    op.drop_table('lab_queue')
