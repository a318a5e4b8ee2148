import os

from hypothesis import HealthCheck, settings

# Derandomized by default so that CI is reproducible; HYPOTHESIS_PROFILE=explore searches afresh.
settings.register_profile(
    "ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("explore", deadline=None, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# Modules that run whole chains of gearmon nodes as processes (a router, simulators, monitors,
# recorders, viewers), or many gearmon commands as processes each running the model or a chart:
# seconds to minutes each. They are marked `slow`, so that
# `pytest -m "not slow"` is the fast inner loop; `make test` (plain pytest) still runs every test.
# A single long test elsewhere carries @pytest.mark.slow itself.
SLOW_MODULES = {
    "test_alarm_once_across_restart", "test_analyze", "test_cli_charts", "test_cli_model", "test_detector", "test_ecosystem", "test_faults",
    "test_fuzz_live", "test_gearbox_ids", "test_ingest", "test_monitor_state_dir", "test_recover_resync",
    "test_reliability_bad_input", "test_reliability_loss", "test_reliability_soak", "test_security",
    "test_sim_samples", "test_source", "test_stale_after_restart", "test_stream", "test_stream_scaleout",
    "test_stream_up", "test_study", "test_view_live",
}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if item.path.stem in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
