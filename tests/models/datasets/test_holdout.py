"""Validation maps held out of the training maps: whole sites, deterministic."""

from __future__ import annotations

from models.datasets.holdout import hold_out_validation


def test_held_out_maps_are_whole_sites_and_about_a_fifth() -> None:
    site_of = {f"m{i}": f"site{i // 2}" for i in range(10)}  # five sites of two maps
    held = hold_out_validation(site_of, seed=3)
    assert len(held.val) == 2 and set(held.train) | set(held.val) == set(site_of)
    assert not set(held.train) & set(held.val)
    val_sites = {site_of[m] for m in held.val}
    assert not val_sites & {site_of[m] for m in held.train}  # no site on both sides
    assert hold_out_validation(site_of, seed=3) == held  # deterministic
    assert "site" in held.note and ", ".join(held.val) in held.note


def test_at_least_one_map_is_held_out_and_one_site_kept() -> None:
    held = hold_out_validation({"a": "north", "b": "south"})
    assert len(held.val) == 1 and len(held.train) == 1
    # every site is bigger than a fifth of the maps: the smallest is held out
    held = hold_out_validation({"a": "big", "b": "big", "c": "big", "d": "small", "e": "small"})
    assert set(held.val) == {"d", "e"} and set(held.train) == {"a", "b", "c"}


def test_one_site_holds_out_whole_maps_and_says_so() -> None:
    held = hold_out_validation({"a": "x", "b": "x", "c": "x"}, seed=1)
    assert len(held.val) == 1 and len(held.train) == 2
    assert "not on an unseen site" in held.note


def test_one_map_is_not_split_and_says_so() -> None:
    held = hold_out_validation({"only": "x"})
    assert held.train == ("only",) and held.val == ()
    assert "no validation" in held.note and "--val-maps" in held.note
