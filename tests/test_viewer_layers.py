"""The rules of the viewer layer (services/viewer/, its node shell services/nodes/view.py):

- no module of services/viewer/ loads zenoh, the simulator or the study: messages become Rerun
  calls the same way live and offline, and only the node shell subscribes;
- the inbox, the envelope and the text panels load no rerun either: they are plain Python/numpy,
  and what is logged is decided in rerun_view.py alone.

Each import is checked in a fresh interpreter (this one has imported everything already).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from test_recording_layers import loaded_packages

ROOT = Path(__file__).resolve().parents[1]
VIEWER_MODULES = sorted(f"services.viewer.{p.stem}" for p in (ROOT / "services" / "viewer").glob("*.py")
                        if p.stem != "__init__")


def test_the_viewer_package_is_listed():
    assert {"services.viewer.rerun_view", "services.viewer.offline", "services.viewer.sinks"} <= set(VIEWER_MODULES)


@pytest.mark.parametrize("module", VIEWER_MODULES)
def test_viewer_modules_load_no_zenoh_model_or_study(module):
    loaded = loaded_packages(module)
    assert "services" in loaded  # the check sees what the module really imports
    assert not loaded & {"zenoh", "gearmodel", "study"}, f"{module} loads {sorted(loaded & {'zenoh', 'gearmodel', 'study'})}"


@pytest.mark.parametrize("module", ["services.viewer.inbox", "services.viewer.envelope", "services.viewer.markdown"])
def test_the_plain_parts_load_no_rerun(module):
    assert "rerun" not in loaded_packages(module)


def test_the_node_shell_is_where_zenoh_comes_in():
    assert {"zenoh", "rerun"} <= loaded_packages("services.nodes.view")
