"""Heuristics as data: built-ins, aliases, user files and the state logic."""

from __future__ import annotations

import pytest

from emoswarm.config import ConfigError
from emoswarm.heuristics import BUILTIN, STATES, Heuristic, resolve_heuristic


def test_builtins_are_the_papers():
    assert BUILTIN["rs"].invite_states == frozenset()
    assert BUILTIN["rsii"].invite_states == frozenset(STATES)
    assert BUILTIN["hl"].invite_states == frozenset({"HL-LH"})
    for alias, name in [
        ("random-search", "rs"),
        ("random-search-immediate-invite", "rsii"),
        ("hunger-loneliness", "hl"),
        ("HL", "hl"),
    ]:
        assert resolve_heuristic(alias) is BUILTIN[name]


def test_hl_invites_only_when_satiated_and_lonely():
    hl = BUILTIN["hl"]
    assert hl.invites(10, 90) and hl.invites(50, 51)
    assert not hl.invites(51, 90) and not hl.invites(10, 50) and not hl.invites(90, 10)


def test_boundary_option_puts_the_threshold_value_on_either_side():
    low = BUILTIN["hl"]
    high = low.with_options(boundary="high")
    assert low.invites(50, 60) and not high.invites(50, 60)
    assert not low.invites(40, 50) and high.invites(40, 50)


def test_user_heuristic_file(tmp_path):
    path = tmp_path / "lonely.toml"
    path.write_text('invite_states = ["HL-LH", "HH-LH"]\nloneliness_threshold = 60\n')
    h = resolve_heuristic(path)
    assert h.name == "lonely" and h.mask == 0b1010
    assert h.invites(90, 61) and not h.invites(90, 60)


def test_bad_heuristics(tmp_path):
    with pytest.raises(ConfigError, match="neither a built-in heuristic"):
        resolve_heuristic("greedy")
    path = tmp_path / "bad.toml"
    path.write_text('invite_states = ["HX-LH"]\n')
    with pytest.raises(ConfigError, match="invite_states"):
        resolve_heuristic(path)
    with pytest.raises(ConfigError, match="hunger_threshold"):
        BUILTIN["hl"].with_options(hunger_threshold=0)


def test_mask_matches_invites():
    for bits in range(16):
        h = Heuristic(
            name="x", invite_states=frozenset(s for k, s in enumerate(STATES) if bits >> k & 1)
        )
        assert h.mask == bits
        for hunger, lonely, k in [(10, 10, 0), (10, 90, 1), (90, 10, 2), (90, 90, 3)]:
            assert h.invites(hunger, lonely) == bool(bits >> k & 1)
