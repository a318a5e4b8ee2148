import os
import shutil
import tempfile

import pytest
from hypothesis import HealthCheck, settings

# A monitor given no --state-dir keeps its state under $XDG_STATE_HOME/gearmon. While the tests run
# that is a folder of their own (the nodes they start inherit it), never the user's home; and it
# stays empty: every test passes its own state folder, and one that leaves anything there fails.
DEFAULT_STATE_HOME = tempfile.mkdtemp(prefix="gearmon-tests-state-")
os.environ["XDG_STATE_HOME"] = DEFAULT_STATE_HOME


@pytest.fixture(autouse=True)
def _nothing_in_the_default_state_dir():
    yield
    left = sorted(os.listdir(DEFAULT_STATE_HOME))
    if left:
        for name in left:
            shutil.rmtree(os.path.join(DEFAULT_STATE_HOME, name), ignore_errors=True)
        pytest.fail(f"the test wrote into the default state folder ($XDG_STATE_HOME: {left}); pass a state dir of its own")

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
    "test_fuzz_live", "test_gearbox_ids", "test_group_failover", "test_ingest", "test_monitor_state_dir", "test_recover_resync",
    "test_reliability_bad_input", "test_reliability_loss", "test_reliability_soak", "test_security",
    "test_sim_samples", "test_source", "test_stale_after_restart", "test_stream", "test_stream_scaleout",
    "test_stream_up", "test_study", "test_view_live",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.stem in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
