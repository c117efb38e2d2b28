"""The service's settings (service.config): bad values are refused when the settings are read."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from service.config import ServiceSettings
from service.rollouts.lifecycle import default_plan


def test_a_bad_rollout_plan_is_refused_with_the_setting_and_the_field_named() -> None:
    """Parsed only at the first rollout, a typo started a server whose rollouts and policy runs
    then failed with a 500."""
    for plan, why in (('{"alpah": 0.05}', "alpah: Extra inputs are not permitted"),
                      ('{"alpha": 2}', "alpha: Input should be less than 0.5"),
                      ("alpha=0.05", "Invalid JSON")):
        with pytest.raises(ValidationError) as exc:
            ServiceSettings(rollout_plan=plan)
        err = exc.value.errors()
        assert [e["loc"] for e in err] == [("rollout_plan",)]
        assert "FIDELITY_ROLLOUT_PLAN" in err[0]["msg"] and why in err[0]["msg"], err[0]["msg"]


def test_a_good_rollout_plan_is_the_default_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FIDELITY_ROLLOUT_PLAN", '{"alpha": 0.1, "ramp": [0.2, 1.0]}')
    plan = default_plan(ServiceSettings())
    assert plan.alpha == 0.1 and plan.ramp == (0.2, 1.0)
    assert default_plan(ServiceSettings(rollout_plan="")).alpha == 0.05
