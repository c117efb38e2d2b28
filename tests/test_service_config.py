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


@pytest.mark.parametrize("var,value,needle", [
    ("FIDELITY_ROLLOUT_PLAN", '{"alpah": 0.05}', "FIDELITY_ROLLOUT_PLAN is not a rollout plan: alpah"),
    ("FIDELITY_MAX_BATCH", "abc", "FIDELITY_MAX_BATCH: Input should be a valid integer"),
])
def test_serve_refuses_a_bad_setting_in_one_line(tmp_path, var: str, value: str, needle: str) -> None:  # type: ignore[no-untyped-def]
    """`fidelity serve` with a bad setting: one line naming the variable and exit 2 (it was a
    pydantic traceback and exit 1), before it touches the database."""
    import os
    import subprocess

    from service.testing import FIDELITY

    env = {**os.environ, var: value, "FIDELITY_DATABASE_URL": f"sqlite:///{tmp_path / 'db.sqlite3'}"}
    r = subprocess.run([FIDELITY, "serve", "--port", "0"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fidelity serve: error: {needle}"), r.stderr
    assert not (tmp_path / "db.sqlite3").exists()
