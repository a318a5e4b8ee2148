"""The rules of the recording layer (services/recording/, the format in schemas/recording.py):

- reading, inspecting, recovering and writing a recording load neither zenoh nor rerun nor the
  simulator (a user inspecting a file needs no Zenoh; the recorder's pure parts and its settings
  are usable without it); the format itself loads no mcap either;
- the mcap writer's private parts are touched in one file only, services/recording/chunk_buffer.py;
- the layer prints nothing and parses no arguments: the commands around it do.

Each import is checked in a fresh interpreter (this one has imported everything already).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RECORDING_MODULES = [
    "services.recording.reader",
    "services.recording.writer",
    "services.recording.recover",
    "services.recording.inspect",
    "services.recording.recorder",
    "services.tools.inspect",
    "services.tools.recover",
    "services.settings.record",
]


def loaded_packages(module: str) -> set[str]:
    """The top-level packages loaded by importing ``module`` in a fresh interpreter."""
    code = (
        "import importlib, json, sys; importlib.import_module(sys.argv[1]); "
        "print(json.dumps(sorted({name.split('.')[0] for name in sys.modules})))"
    )
    out = subprocess.run([sys.executable, "-c", code, module], cwd=ROOT, capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout))


@pytest.mark.parametrize("module", RECORDING_MODULES)
def test_recording_modules_load_no_zenoh_rerun_or_model(module):
    loaded = loaded_packages(module)
    assert "mcap" in loaded  # the check sees what the module really imports
    assert not loaded & {"zenoh", "rerun", "gearmodel"}, f"{module} loads {sorted(loaded & {'zenoh', 'rerun', 'gearmodel'})}"


def test_recording_format_loads_no_mcap():
    loaded = loaded_packages("schemas.recording")
    assert "msgspec" in loaded
    assert not loaded & {"mcap", "zenoh", "rerun", "gearmodel", "services"}


def test_mcap_private_api_only_in_chunk_buffer():
    private = re.compile(r"_Writer__|_chunk_builder|_ChunkBuilder")
    users = sorted(
        str(path.relative_to(ROOT))
        for top in ("services", "schemas", "bench", "study")
        for path in (ROOT / top).rglob("*.py")
        if private.search(path.read_text(encoding="utf-8"))
    )
    assert users == ["services/recording/chunk_buffer.py"]


def test_recording_layer_prints_nothing_and_parses_no_arguments():
    """The commands (services/nodes/record.py, services/tools/) talk to the user; the layer
    returns what it found and raises RecordingError."""
    found = []
    for path in sorted((ROOT / "services" / "recording").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                found += [f"{path.name}: imports {n}" for n in names if n.split(".")[0] == "argparse"]
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                found.append(f"{path.name}:{node.lineno}: print()")
            elif isinstance(node, ast.Attribute) and node.attr in ("stdout", "stderr") and \
                    isinstance(node.value, ast.Name) and node.value.id == "sys":
                found.append(f"{path.name}:{node.lineno}: sys.{node.attr}")
    assert found == []
