"""One gearbox-id rule, everywhere: a key or an argument whose gearbox id ends in a newline (which
Python's '$' lets through) is refused and counted, never fatal.

It used to kill the monitor a second after one put on ``gearmon/x\\n/accel`` (its status could not
be built), make the viewer exit 2 and analyze crash on a recording holding it; ``gearmon sim
--gearbox $'gb1\\n'`` was accepted, then crashed. Here the live nodes are real processes behind a
real router, and the recording is the one the recorder made of it.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zenoh
from pydantic import ValidationError

from schemas import accel_chunk, keys
from schemas.messages import MESSAGES, NodeStatus
from test_reliability_harness import Node, client_config, connected_to, free_port, run_gearmon, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

FS, CHUNK, WINDOW, LEARN = 30800.0, 308, 2800, 5
BAD_IDS = ["x\n", "gb1\n", "\ngb1", "gb 1", "g/1", "node", "", "a" * 65, "gb1\r", "gb1\x00"]


@pytest.mark.parametrize("bad", BAD_IDS)
def test_the_one_rule_refuses_every_bad_id_in_keys_and_every_message(bad):
    assert not keys.is_gearbox_id(bad)
    with pytest.raises(ValueError):
        keys.check_gearbox_id(bad)
    status = dict(gearbox=bad, node="monitor-1", role="monitor", state="running", wall_time_s=0.0)
    with pytest.raises(ValidationError):
        NodeStatus(**status)
    # Every message with a gearbox field goes through the same rule.
    for name, model in MESSAGES.items():
        if "gearbox" in model.model_fields:
            assert "pattern" in json.dumps(model.model_json_schema()), name


@pytest.mark.parametrize("good", ["gb1", "g", "gb-1.a_B", "a" * 64])
def test_good_ids_pass(good):
    assert keys.check_gearbox_id(good) == good
    assert NodeStatus(gearbox=good, node="n", role="monitor", state="running", wall_time_s=0.0).gearbox == good


def test_patterns_are_matched_whole():
    for bad in ["gb-*\n", "*\n", "**\n"]:
        with pytest.raises(ValueError):
            keys.check_gearbox_pattern(bad)
    assert keys.check_gearbox_pattern("gb-*") == "gb-$*"


PATTERNS = ["*", "**", "gb1", "gb-*", "gb-$*", "*-1", "g*b*1", "rig.acc_*", "a", "$*", "gb**", "gb-$*$*", "*$*"]
IDS = ["gb1", "gb-1", "gb-", "gb-12", "xgb-1", "rig.acc_x", "rig.acc_", "a", "ab", "g-b-1", "gb1.acc"]


@pytest.mark.parametrize("pattern", PATTERNS)
def test_the_one_pattern_matcher_selects_what_a_zenoh_subscriber_receives(pattern):
    # keys.gearbox_matches decides without zenoh (offline readers); zenoh's own key-expression
    # intersection of the subscribed key with each gearbox's is the reference.
    subscribed = zenoh.KeyExpr(keys.accel(keys.check_gearbox_pattern(pattern)))
    for gearbox in IDS:
        assert keys.gearbox_matches(pattern, gearbox) == subscribed.intersects(zenoh.KeyExpr(keys.accel(gearbox))), \
            (pattern, gearbox)
    for bad in ("a/b", "gb$1", "a$"):  # zenoh takes '$' only in '$*'
        with pytest.raises(ValueError, match="gearbox pattern"):
            keys.gearbox_matches(bad, "a")


@pytest.mark.parametrize("command", ["sim", "monitor", "alarms", "up"])
def test_a_cli_gearbox_with_a_newline_is_one_line_and_exit_2_before_any_connection(tmp_path, command):
    # No router listens on that port: a node that got past its arguments would wait there.
    where = [] if command == "up" else ["--connect", f"tcp/127.0.0.1:{free_port()}"]
    result = run_gearmon([command, "--gearbox", "gb1\n", *where], tmp_path, timeout=60)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "gearbox" in lines[0], result.stderr
    assert "Traceback" not in result.stderr and not list(tmp_path.iterdir())


def test_a_newline_in_a_key_is_refused_and_counted_by_every_live_node_and_offline(tmp_path):
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    state = tmp_path / "state"
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10)
        monitor = Node(["monitor", "--gearbox", "*", "--learn", str(LEARN), "--state-dir", str(state), *connect],
                       tmp_path).start()
        recorder = Node(["record", "--out", str(tmp_path / "run.mcap"), "--state-timeout", "0.1", *connect],
                        tmp_path).start()
        view = Node(["view", "--headless", "--save", str(tmp_path / "live.rrd"), *connect], tmp_path).start()
        nodes = [monitor, recorder, view]
        statuses: list[NodeStatus] = []
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber(keys.status("g1"), lambda s: statuses.append(
                NodeStatus.model_validate_json(s.payload.to_bytes())))  # the monitor's only: see below
            good = session.declare_publisher(keys.accel("g1"), congestion_control=zenoh.CongestionControl.BLOCK)
            for node in nodes:
                assert wait_for(lambda: connected_to(node.pid, port) or not node.alive(), 60), node.stderr()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)),
                            30), monitor.stderr()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                            30), recorder.stderr()
            assert wait_for(lambda: good.matching_status.matching, 30)
            rng = np.random.default_rng(5)
            index = 0

            def put_good(windows: int) -> None:
                nonlocal index
                for _ in range(windows * WINDOW // CHUNK + 1):
                    good.put(accel_chunk.encode(index, FS, index / FS, rng.normal(0, 0.08, CHUNK).astype("<f4")))
                    index += CHUNK

            put_good(2)
            bad_chunk = accel_chunk.encode(0, FS, 0.0, rng.normal(0, 0.08, CHUNK).astype("<f4"))
            tach = json.dumps({"schema_version": 1, "gearbox": "x\n", "sample_rate": FS, "block_start_index": 0,
                               "block_end_index": CHUNK, "pulse_indices": [10]})
            sent = 0
            for bad in ["x\n", "gb1\n", "node"]:
                for _ in range(3):
                    session.put(f"gearmon/{bad}/accel", bad_chunk, congestion_control=zenoh.CongestionControl.BLOCK)
                    session.put(f"gearmon/{bad}/tach", tach, congestion_control=zenoh.CongestionControl.BLOCK)
                    sent += 2
                session.put(f"gearmon/{bad}/status", b"{}")
            put_good(LEARN + 3)
            # Well past the housekeeping turn that used to fail: several statuses of g1 after the
            # bad keys, all counting them, the baseline learned, every node still up.
            def mine():
                return [s for s in statuses if s.role == "monitor"]

            assert wait_for(lambda: mine() and mine()[-1].counters.get("invalid_ids", 0) == sent
                            and mine()[-1].state == "monitoring", 30), (mine()[-1:], monitor.stderr())
            seen = len(mine())
            assert wait_for(lambda: len(mine()) >= seen + 2, 10), monitor.stderr()
            assert all(n.alive() for n in nodes), [n.stderr() for n in nodes if not n.alive()]
        codes = {n.name: n.stop() for n in nodes}
    assert codes == {"monitor": 0, "record": 0, "view": 0}, codes
    statuses = [s for s in statuses if s.role == "monitor"]
    for node in nodes:
        assert "Traceback" not in node.stderr(), node.stderr()
    assert statuses[-1].counters["invalid_ids"] == sent  # 3 ids x (3 accel + 3 tach); a status makes no stream
    assert "ignoring data on keys with an invalid gearbox id" in monitor.stderr()
    assert sorted(p.name for p in state.iterdir()) == ["g1.baseline.json", "g1.state.json"]

    # Offline: the recording holds the bad keys; analyze and the viewer skip them and go on.
    recording = tmp_path / "run.mcap"
    from services.recording.reader import RecordingReader

    topics = {m.topic for m in RecordingReader(str(recording)).messages()}
    assert "gearmon/x\n/accel" in topics
    analyzed = run_gearmon(["analyze", str(recording), "--learn", str(LEARN)], tmp_path)
    assert analyzed.returncode == 0 and "Traceback" not in analyzed.stderr, analyzed.stderr
    assert "g1:" in analyzed.stdout and "keys whose gearbox id is not valid" in analyzed.stdout, analyzed.stdout
    viewed = run_gearmon(["view", str(recording), "--save", str(tmp_path / "offline.rrd")], tmp_path)
    assert viewed.returncode == 0 and "Traceback" not in viewed.stderr, viewed.stderr
    print(f"{sent} messages on bad keys: monitor, recorder and viewer alive, g1 monitored "
          f"({statuses[-1].counters['windows']} windows); analyze: {analyzed.stdout.splitlines()[-1]}")


def test_a_certificate_name_with_a_trailing_newline_is_refused(tmp_path):
    """The same trap in deploy/make_certs.py: a node name is matched whole."""
    import subprocess
    import sys

    from test_reliability_harness import ROOT

    for name in ["router\n", "monitor\r"]:
        result = subprocess.run([sys.executable, str(ROOT / "deploy" / "make_certs.py"), str(tmp_path / "certs"), name],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and "node name" in result.stderr, result.stderr
    assert not (tmp_path / "certs").exists()
