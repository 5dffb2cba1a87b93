"""The configuration: shipped scenarios, extends, dotted overrides and clear errors."""

from __future__ import annotations

import pytest

from emoswarm.config import Config, ConfigError, list_scenarios, load_scenario, parse_value


def test_paper_scenarios_hold_the_papers_numbers():
    a, b = load_scenario("paper-a"), load_scenario("paper-b")
    for cfg in (a, b):
        assert cfg.robots.count == 60 and cfg.steps == 1500 and cfg.field.size == 40
        assert cfg.robots.step_length == 0.5 and cfg.robots.capacity == 100
        assert cfg.robots.graze_rate == 1 and cfg.invite.range == 30 and cfg.invite.power == 0.05
        assert cfg.prey_total == 6000 and cfg.prey.radius == 1
    assert a.release.points == [(0, 0), (40, 40)]
    assert len(b.release.points) == 4 and b.name == "paper-b" and a.name == "paper-a"
    assert set(list_scenarios()) >= {"paper-a", "paper-b"}


def test_required_keys_exist_with_their_names():
    cfg = load_scenario(
        "paper-a",
        {
            "steps": 10,
            "robots.count": 7,
            "robots.step_length": 0.25,
            "robots.capacity": 20,
            "invite.range": 5,
            "invite.power": 0.1,
        },
    )
    assert (cfg.steps, cfg.robots.count, cfg.robots.step_length) == (10, 7, 0.25)
    assert (cfg.robots.capacity, cfg.invite.range, cfg.invite.power) == (20, 5, 0.1)


def test_user_file_extends_a_shipped_one(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('extends = "paper-b"\n[invite]\nrange = 12.5\n')
    cfg = load_scenario(path)
    assert cfg.name == "mine" and cfg.invite.range == 12.5
    assert len(cfg.release.points) == 4 and cfg.robots.count == 60
    assert load_scenario(str(path), {"invite.power": 1.0}).invite.power == 1.0


def test_resolved_config_round_trips(tmp_path):
    import tomli_w

    cfg = load_scenario("paper-b", {"directed.signal_lost": "commit"})
    path = tmp_path / "resolved.toml"
    path.write_text(tomli_w.dumps(cfg.to_dict()))
    assert load_scenario(path) == cfg


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"robots.count": 0}, "key 'robots.count' = 0"),
        ({"robots.count": "many"}, "key 'robots.count' = 'many'"),
        ({"robot.count": 5}, "key 'robot'"),
        ({"robots.legs": 5}, "key 'robots.legs'"),
        ({"directed.signal_lost": "sometimes"}, "'live' or 'commit'"),
        ({"hunger.initial": 101}, "key 'hunger.initial' = 101"),
        ({"steps.x": 1}, "'steps' = 1500 is a value"),
        ({"prey.patches": []}, "prey.patches"),
        ({"prey.radius": 30}, "prey.radius"),
    ],
)
def test_bad_values_name_the_key_value_and_allowed(overrides, needle):
    with pytest.raises(ConfigError) as err:
        load_scenario("paper-a", overrides)
    assert needle in str(err.value)


def test_unknown_key_lists_the_known_ones():
    with pytest.raises(ConfigError, match="known keys here: .*count"):
        load_scenario("paper-a", {"robots.cuont": 3})


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="neither a shipped scenario"):
        load_scenario("paper-z")
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)
    loop = tmp_path / "loop.toml"
    loop.write_text(f'extends = "{loop}"\n')
    with pytest.raises(ConfigError, match="extends itself"):
        load_scenario(loop)


def test_parse_value():
    assert parse_value("3") == 3 and parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("[[0, 0], [1, 1]]") == [[0, 0], [1, 1]]
    assert parse_value("commit") == "commit"


def test_config_is_frozen():
    cfg = Config()
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen error type
        cfg.steps = 3
