"""The pytest plugin, in a pytest run of its own (pytester): hil_run and hil_campaign."""

from __future__ import annotations

from importlib import metadata

from .conftest import SCEN, SMALL


def _plugin_args() -> list[str]:
    """The entry point loads the plugin once the package is installed with it; else -p."""
    names = {ep.name for ep in metadata.entry_points(group="pytest11")}
    return [] if "hilbench" in names else ["-p", "testbench.pytest_plugin"]


def test_hil_run_and_hil_campaign(pytester) -> None:
    (pytester.path / "camp.toml").write_text(SMALL.replace("{scen}", str(SCEN)))
    pytester.makepyfile(f'''
def test_case1(hil_run):
    result = hil_run("{SCEN}/hovercraft_case1.toml", clock="lockstep", duration=1.0,
                     overrides={{"link.impair.to_controller.loss": 0.1,
                                "criteria.max_deadline_miss_ratio": 1.0}})
    assert result.verdict == "pass" and result.passed
    assert result.metrics.tracking.rmse_pos_m < 1.25
    assert (result.out_dir / "log.mcap").exists()

def test_unknown_override(hil_run):
    import pytest
    from hil.errors import ConfigError
    with pytest.raises(ConfigError, match="closest: loss"):
        hil_run("{SCEN}/hovercraft_case1.toml", overrides={{"link.impair.to_plant.los": 1}})

def test_campaign(hil_campaign):
    summary = hil_campaign("camp.toml", jobs=2, report=False)
    assert summary.passed and summary.counts["pass"] == 4
    assert summary.case("uncertainty=0.2_loss=0.2").metrics.rmse_pos_m > 0
''')
    result = pytester.runpytest(*_plugin_args())
    result.assert_outcomes(passed=3)
