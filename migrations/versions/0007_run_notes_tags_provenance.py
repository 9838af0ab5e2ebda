"""notes and tags on runs and experiments (provenance lives in the run's snapshot JSON)

Revision ID: 0007
Revises: 0003 (was 0002 before rebasing on main, which has 0003)
Create Date: 2026-12-14 10:00:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0003'
branch_labels = None
depends_on = None

TABLES = ('experiments', 'runs')


def upgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(sa.Column('notes', sa.Text(), server_default='', nullable=False))
            # a JSON list of short strings: the same column type on SQLite and Postgres
            batch_op.add_column(sa.Column('tags', sa.JSON(), server_default=sa.text("'[]'"), nullable=False))


def downgrade() -> None:
    for table in reversed(TABLES):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column('tags')
            batch_op.drop_column('notes')
