"""The example settings file of every node (deploy/config/<node>.toml) loads as that node loads
it (`gearmon <node> --config FILE`), and sets what it shows."""

from __future__ import annotations

import argparse
import importlib
import tomllib
from pathlib import Path

import pytest

from services.settings import SECTIONS, load

CONFIGS = Path(__file__).resolve().parents[1] / "deploy" / "config"


def test_every_node_has_an_example():
    assert sorted(p.stem for p in CONFIGS.glob("*.toml")) == sorted(SECTIONS)


@pytest.mark.parametrize("node", sorted(SECTIONS))
def test_the_example_loads_and_its_settings_are_taken(node):
    module, name = SECTIONS[node]
    model = getattr(importlib.import_module(module), name)
    path = CONFIGS / f"{node}.toml"
    settings = load(model, argparse.Namespace(config=str(path)), node)
    data = tomllib.loads(path.read_text())
    given = {**{k: v for k, v in data.items() if not isinstance(v, dict)}, **data.get(node, {})}
    assert given, f"{path} sets nothing"
    for key, value in given.items():
        got = getattr(settings, key)
        assert str(got) == str(value) or got == value or [str(g) for g in got] == value, (key, got, value)
