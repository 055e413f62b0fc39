"""topomap.graph.values: the built map's value types."""

from __future__ import annotations

import numpy as np
import pytest

from topomap.graph import VisibilityTable


def test_visibility_table_checks_shapes() -> None:
    with pytest.raises(ValueError, match=r"pixel has shape \(1,\), expected \(1, 2\)"):
        VisibilityTable(viewer=np.zeros(1, np.int64), camera=np.zeros(1, np.int64),
                        target=np.zeros(1, np.int64), pixel=np.zeros(1))  # fmt: skip
