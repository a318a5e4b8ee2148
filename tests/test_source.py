"""A recording says what made it: the simulator answers gearmon/<gearbox>/source with its whole
configuration, the recorder stores it as metadata (for a simulator running when the recording
starts, and for one that starts later), and `gearmon inspect` prints it.

Real nodes as subprocesses on 127.0.0.1; the file is read back with the mcap indexed reader."""

from __future__ import annotations

import json

import jsonschema
import zenoh
from mcap.reader import make_reader

from gearmodel.parameters import GearParameters
from schemas import keys
from schemas.generate import JSON_DIR
from schemas.messages import NodeStatus, Source
from schemas.recording import metadata_base_name
from test_reliability_harness import Node, Traffic, client_config, free_port, run_gearmon, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

SOURCE_SCHEMA = json.loads((JSON_DIR / "source.schema.json").read_text())


def connect(port: int) -> list[str]:
    return ["--connect", f"tcp/127.0.0.1:{port}"]


def test_the_recording_holds_the_configuration_of_every_simulator_and_inspect_prints_it(tmp_path):
    port = free_port()
    out = tmp_path / "run.mcap"
    running: list[str] = []  # sim ids whose 'running' status arrived
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10), router.stderr()
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/*/status", lambda s: running.append(
                NodeStatus.model_validate_json(s.payload.to_bytes()).gearbox))
            # g1 runs before the recorder starts (the recorder's start query finds it) ...
            early = Node(["sim", "--gearbox", "g1", "--crack", "0.05", "--onset", "2", "--seed", "7",
                          "--noise-var", "0.002", "--chunk", "616", "--speed", "2", *connect(port)],
                         tmp_path, name="sim-g1").start()
            assert wait_for(lambda: "g1" in running, 60), early.stderr()
            # ... and answers the query itself while it runs.
            replies = [r.ok for r in session.get(keys.source("*"), timeout=5.0) if r.ok is not None]
            assert [str(r.key_expr) for r in replies] == [keys.source("g1")]
            live = Source.model_validate_json(replies[0].payload.to_bytes())
            recorder = Node(["record", "--out", str(out), "--state-timeout", "1", *connect(port)], tmp_path).start()
            # Its token is declared once it has asked and subscribed.
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                            30), recorder.stderr()
            # ... g2 starts after it and ends before it (as in `gearmon up`): asked when its status arrives.
            traffic = Traffic(session)
            late = Node(["sim", "--gearbox", "g2", "--speed", "max", "--duration", "1", *connect(port)],
                        tmp_path, name="sim-g2").start()
            assert late.wait(60) == 0, late.stderr()
            # Everything of g2 handled by the recorder (the source's answer came before its last status).
            assert traffic.recorder_has_all("g2"), traffic.last("record", "g2")
            assert early.stop() == 0, early.stderr()
            assert recorder.stop() == 0, recorder.stderr()

    with open(out, "rb") as f:  # the indexed reader: the file was finished
        records = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    sources: dict[str, list[dict]] = {}
    for name, data in records:
        if name.startswith("gearmon.source/"):
            # each name once in the file: the n-th record of a gearbox's source is gearmon.source/<gb>#n
            assert data["gearbox"] == metadata_base_name(name).split("/", 1)[1] and data["role"] == "sim"
            sources.setdefault(data["gearbox"], []).append(json.loads(data["source"]))
    assert set(sources) == {"g1", "g2"}, [n for n, _ in records]
    assert len({n for n, _ in records}) == len(records)
    for docs in sources.values():
        for doc in docs:
            jsonschema.validate(doc, SOURCE_SCHEMA)
    g1, g2 = Source.model_validate(sources["g1"][0]), Source.model_validate(sources["g2"][0])
    assert g1 == live
    assert (g1.crack, g1.onset_s, g1.seed, g1.noise_var, g1.chunk, g1.speed, g1.duration_s, g1.dof) == (
        0.05, 2.0, 7, 0.002, 616, 2.0, None, "y1")
    assert (g2.crack, g2.onset_s, g2.seed, g2.noise_var, g2.chunk, g2.speed, g2.duration_s) == (
        0.0, 0.0, 0, 0.001, 308, None, 1.0)
    assert g1.sample_rate == g2.sample_rate == GearParameters().fs
    # The parameters restore the model exactly.
    assert GearParameters.model_validate(g1.parameters) == GearParameters()
    from services import gearmon_version

    assert g1.gearmon_version == gearmon_version() != "unknown"

    text = run_gearmon(["inspect", str(out)], tmp_path)
    assert text.returncode == 0, text.stderr
    section = text.stdout.split("\nsources\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert any(line.startswith(f"  g1: sim {g1.node} (gearmon {g1.gearmon_version}): crack 0.05 from 2.0 s, "
                               f"noise_var 0.002, seed 7") and "chunk 616, speed 2x" in line for line in section), section
    assert any(line.startswith("  g2: sim ") and "speed max, duration 1 s" in line for line in section), section
    doc = json.loads(run_gearmon(["inspect", str(out), "--json"], tmp_path).stdout)
    assert Source.model_validate(doc["sources"]["g1"][0]) == g1


def test_the_recorder_asks_a_source_once_per_simulator_node_and_a_monitor_per_phase():
    from schemas.recording import source_record
    from services.recording.recorder import PhaseWatch
    from services.recording.writer import Received

    def status(gearbox, node, role, state):
        payload = NodeStatus(gearbox=gearbox, node=node, role=role, state=state, wall_time_s=0.0)
        return Received(keys.status(gearbox), payload.model_dump_json().encode(), "", 0)

    watch = PhaseWatch()
    asked = [watch.queries(item) for item in [
        status("g1", "sim-a", "sim", "starting"), status("g1", "sim-a", "sim", "running"),
        status("g1", "monitor-1", "monitor", "learning"), status("g2", "sim-b", "sim", "running"),
        status("g1", "sim-c", "sim", "starting"),  # the simulator restarted: a new node, asked again
        Received(keys.status("g1"), b"[1, 2]", "", 0), Received(keys.accel("g1"), b"\x00" * 8, "", 0),
    ]]
    assert asked == [[keys.source("g1")], [], [keys.state("g1")], [keys.source("g2")], [keys.source("g1")], [], []]
    assert source_record(keys.source("g1"), '{"role": "sim"}') == (
        "gearmon.source/g1", {"gearbox": "g1", "role": "sim", "source": '{"role": "sim"}'})
    assert source_record(keys.source("g1"), "not json") is None
    assert source_record(keys.source("g1"), "[1]") is None
