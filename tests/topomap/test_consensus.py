from __future__ import annotations

from topomap.consensus import latest_labels, majority
from topomap.model import Traversability

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_latest_label_per_annotator_wins() -> None:
    latest = latest_labels([(3, "ann", U), (3, "bob", T), (3, "ann", T), (4, "ann", K)])
    assert latest == {(3, "ann"): T, (3, "bob"): T, (4, "ann"): K}


def test_majority_abstains_on_cant_tell_and_ties_are_untraversable() -> None:
    latest = {
        (1, "a"): T, (1, "b"): T, (1, "c"): U,  # 2 to 1
        (2, "a"): T, (2, "b"): U,  # tie
        (3, "a"): K, (3, "b"): U,  # can't tell abstains
        (4, "a"): K,  # nobody could judge
    }  # fmt: skip
    assert majority(latest) == {1: T, 2: U, 3: U}
