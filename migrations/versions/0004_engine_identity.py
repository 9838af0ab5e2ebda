"""engine identity: an engine token is bound to one engine name

Revision ID: 0004
Revises: 0006
Create Date: 2026-12-20 09:00:00

Existing engine tokens are bound to the engine they registered (the first one, by id, if a token
registered several: the others then need a token of their own).
"""
import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0006'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('api_tokens', schema=None) as batch_op:
        batch_op.add_column(sa.Column('engine_name', sa.String(length=100), nullable=True))
    op.execute("UPDATE api_tokens SET engine_name = (SELECT e.name FROM engines e WHERE e.id = "
               "(SELECT MIN(e2.id) FROM engines e2 WHERE e2.token_id = api_tokens.id)) "
               "WHERE kind = 'engine'")


def downgrade() -> None:
    with op.batch_alter_table('api_tokens', schema=None) as batch_op:
        batch_op.drop_column('engine_name')
