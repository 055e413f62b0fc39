"""index predictions by (model, image): a node's image predictions replaced without a scan

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

from alembic import op


revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index(
        'ix_predictions_model_image',
        'predictions',
        ['model_id', 'image_id'],
        unique=False,
        if_not_exists=True,
    )


def downgrade() -> None:
    op.drop_index('ix_predictions_model_image', table_name='predictions', if_exists=True)
