"""The planner's deploy-file options: defaults, and bad values named with the fix."""

from __future__ import annotations

from typing import Any

import pytest

from placemate.runtime.config import ConfigError, parse_deploy

pytestmark = pytest.mark.timeout(30)


def planner_options(table: dict[str, Any]) -> Any:
    return parse_deploy({"processes": {"planner": table}}).processes["planner"].options


def test_defaults_and_overrides() -> None:
    o = planner_options({})
    assert (o.profile, o.horizon, o.width, o.top_x, o.seed, o.step_period) == (
        "calibrated", 2, 8, 0.0, 0, 1.0)
    assert o.preview_period <= 0.1 and o.place_min is None and o.reachable_only
    o = planner_options({"profile": "paper", "horizon": 3, "width": 5, "place_min": 0.9})
    assert o.solver_config(4).seed == 4 and o.solver_config(4).place_min == 0.9
    assert o.model_config().profile == "paper"


@pytest.mark.parametrize(("table", "named"), [
    ({"profile": "thesis"}, "profile: must be one of calibrated, paper"),
    ({"horizon": 0}, "horizon"),
    ({"width": 0}, "width"),
    ({"top_x": 2.0}, "top_x"),
    ({"place_min": 1.5}, "place_min"),
    ({"step_period": 0.0}, "step_period"),
    ({"preview_period": 0.5}, "preview_period: must be <= 0.1 s"),
    ({"sigma": -1.0}, "sigma"),
    ({"k": 1.5}, "k:"),
    ({"bogus": 1}, "processes.planner.bogus: unknown key"),
])
def test_bad_options_are_named(table: dict[str, Any], named: str) -> None:
    with pytest.raises(ConfigError, match=named):
        planner_options(table)
