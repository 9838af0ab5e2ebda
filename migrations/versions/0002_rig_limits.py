"""lab-set rig limits; idempotency key of engine claims

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 22:55:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('rig_limits',
    sa.Column('rig_name', sa.String(length=100), nullable=False),
    sa.Column('limits', sa.JSON(), nullable=False),
    sa.Column('updated_by', sa.String(length=100), nullable=False),
    sa.Column('updated_at', sa.DateTime(), nullable=False),
    sa.PrimaryKeyConstraint('rig_name', name=op.f('pk_rig_limits'))
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('claim_key', sa.String(length=64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_column('claim_key')
    op.drop_table('rig_limits')
