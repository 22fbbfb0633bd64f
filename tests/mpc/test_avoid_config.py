"""AvoidConfig (TOML ``[avoid]``): defaults, the stated ranges, one line naming the field."""

import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.settings import declared


def test_defaults_are_the_declarations_and_valid():
    cfg = AvoidConfig()
    for s in declared(AvoidConfig):
        assert s.owner == "avoid"
        assert getattr(cfg, s.name) == s.default
    assert cfg.position_rows == 8
    assert AvoidConfig(enabled=False).position_rows == 0
    assert cfg.separation(0.2, 0.3) == pytest.approx(0.6)
    assert AvoidConfig(separation_m=1.5).separation(0.2, 0.3) == 1.5


@pytest.mark.parametrize(
    "field, good, bad, allowed",
    [
        ("margin_m", (0.0, 10.0), (-0.01, 10.5, float("nan"), "1"), "[0, 10] m"),
        ("obstacle_rows", (0, 32), (-1, 33, 2.5, True), "[0, 32]"),
        ("neighbour_rows", (0, 32), (-1, 33), "[0, 32]"),
        ("penalty", (1e-6, 1e8), (0.0, -1.0, 2e8, float("inf")), "(0, 1e+08]"),
        ("right_hand_deg", (0.0, 45.0), (-1.0, 46.0), "[0, 45] deg"),
        ("separation_m", (None, 1e-3, 100.0), (0.0, -1.0, 101.0), "(0, 100] m"),
    ],
)
def test_each_field_is_checked_against_its_range(field, good, bad, allowed):
    for v in good:
        assert getattr(AvoidConfig(**{field: v}), field) == v
    for v in bad:
        with pytest.raises(ConfigError) as exc:
            AvoidConfig(**{field: v})
        err = exc.value
        assert err.field == field and err.owner == "avoid"
        msg = str(err)
        assert msg.startswith(field + " must be") and "\n" not in msg
        assert allowed in msg, msg


def test_rows_given_as_whole_floats_become_ints_and_enabled_must_be_a_bool():
    assert AvoidConfig(obstacle_rows=3.0).obstacle_rows == 3
    assert type(AvoidConfig(obstacle_rows=3.0).obstacle_rows) is int
    with pytest.raises(ConfigError, match="enabled must be true or false"):
        AvoidConfig(enabled=1)
