"""image-level labels

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from alembic import op
import sqlalchemy as sa


revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('image_labels',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('edge_id', sa.Integer(), nullable=False),
    sa.Column('image_id', sa.Integer(), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('annotator', sa.String(length=100), nullable=False),
    sa.Column('created_ns', sa.BigInteger(), nullable=False),
    sa.ForeignKeyConstraint(['edge_id'], ['edges.id'], ),
    sa.ForeignKeyConstraint(['image_id'], ['images.id'], ),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('image_labels', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_image_labels_edge_id'), ['edge_id'], unique=False)


def downgrade() -> None:
    with op.batch_alter_table('image_labels', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_image_labels_edge_id'))
    op.drop_table('image_labels')
