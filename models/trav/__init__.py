"""Trav_θ, the image-level traversability network (paper Sec. III-B).

Only the torch-free configuration is re-exported here, so importing it stays fast; the network
lives in ``models.trav.network``, inference in ``models.trav.predict``, training in
``models.trav.train``, metrics in ``models.trav.evaluate``, checkpoint folders in
``models.trav.checkpoint``, ONNX/TorchScript export in ``models.trav.export`` and the commands
in ``models.trav.cli`` and ``models.trav.inference_cli``.
"""

from models.trav.config import BackboneKind, GoalEncoding, Precision, TrainConfig, TravConfig

__all__ = ["BackboneKind", "GoalEncoding", "Precision", "TrainConfig", "TravConfig"]
