"""run_copies: a run log registered under a second path (the same SHA-256) is a copy of the run, not another run

The runs an older archive registered twice (completed, the same SHA-256) are folded into the first: the later
rows' paths become its copies, their calibrations and certificates its own, their verdicts (the same log's) go.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('run_copies',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('path', sa.Text(), nullable=False),
    sa.Column('registered_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('path')
    )
    conn = op.get_bind()
    first: dict[str, int] = {}
    for id_, digest in conn.execute(sa.text("select id, sha256 from runs where sha256 is not null and status != 'running' "
                                            "order by id")).all():
        keep = first.setdefault(digest, id_)
        if keep == id_:
            continue
        ids = {"keep": keep, "id": id_}
        conn.execute(sa.text("insert into run_copies (run_id, path, registered_at) "
                             "select :keep, log_path, registered_at from runs where id = :id"), ids)
        for table in ('calibrations', 'certificates'):
            conn.execute(sa.text(f"update {table} set run_id = :keep where run_id = :id"), ids)
        conn.execute(sa.text("delete from verdicts where run_id = :id"), ids)
        conn.execute(sa.text("delete from runs where id = :id"), ids)


def downgrade() -> None:
    op.drop_table('run_copies')
