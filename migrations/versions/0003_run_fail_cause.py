"""runs.fail_cause: why a run failed, for code (the reason stays for people)

Existing failed runs are classified from the reason the backend or the engine wrote (the only
record of the cause before this column): the watchdog's "engine heartbeat lost" (possibly
followed by "; N samples recovered afterwards"), the engine's "refused: ..." and "loop process
died (...)"; any other failed run is an engine error.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 10:00:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None

# (reason prefix, cause), first match wins; the literals as written by the code before 0003
_BACKFILL = (("engine heartbeat lost%", "engine_lost"), ("refused:%", "engine_refused"),
             ("loop process died%", "loop_died"))


def upgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('fail_cause', sa.String(length=32), nullable=True))
    runs = sa.table('runs', sa.column('state', sa.String), sa.column('reason', sa.String),
                    sa.column('fail_cause', sa.String))
    failed = (runs.c.state == 'failed') & runs.c.fail_cause.is_(None)
    for prefix, cause in _BACKFILL:
        op.execute(runs.update().where(failed, runs.c.reason.like(prefix)).values(fail_cause=cause))
    op.execute(runs.update().where(failed).values(fail_cause='engine_error'))


def downgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_column('fail_cause')
