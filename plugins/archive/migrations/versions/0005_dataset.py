"""calibrations: the data set a calibration was computed from (descriptor, the manifest's names, its SHA-256)

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('data_path', sa.Text(), nullable=True))
        batch_op.add_column(sa.Column('data_files', sa.Text(), nullable=True))
        batch_op.add_column(sa.Column('data_sha256', sa.String(length=64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.drop_column('data_sha256')
        batch_op.drop_column('data_files')
        batch_op.drop_column('data_path')
