"""Trav_θ, the image-level traversability network (paper Sec. III-B).

Only the torch-free configuration is re-exported here, so importing it stays fast; the network
lives in ``models.trav.network``, inference in ``models.trav.predict``, training in
``models.trav.train`` and metrics in ``models.trav.evaluate``.
"""

from models.trav.config import BackboneKind, GoalEncoding, Precision, TrainConfig, TravConfig

__all__ = ["BackboneKind", "GoalEncoding", "Precision", "TrainConfig", "TravConfig"]
