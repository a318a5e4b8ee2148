"""`gearmon up`: every node started, an alarm printed live after the onset, Ctrl-C (SIGINT) stops
everything cleanly and says where the outputs are."""

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from services.nodes.up import free_port
from test_reliability_harness import client_config

ROOT = Path(__file__).resolve().parents[1]


def test_up_prints_an_alarm_live_and_stops_cleanly_on_ctrl_c(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "up", "--duration", "0", "--speed", "10", "--onset", "2",
         "--learn", "10", "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 120  # start-up on a loaded machine included
        line = ""
        while time.monotonic() < deadline and not line.startswith("RAISED"):
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "up exited before printing an alarm"
        assert line.startswith("RAISED"), "no alarm within two minutes"
    finally:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "Outputs:" in stderr and str(out / "state") in stderr
    alarms = [json.loads(x) for x in (out / "alarms.jsonl").read_text().splitlines()]
    assert alarms and alarms[0]["transition"] == "raised" and alarms[0]["window_start_s"] >= 2.0
    assert (out / "state" / "gb1.baseline.json").exists() and (out / "state" / "gb1.state.json").exists()
    for module, name in (("nodes/record.py", "gearmon.mcap"), ("nodes/view.py", "gearmon.rrd")):
        if (ROOT / "services" / module).exists():
            assert (out / name).stat().st_size > 0, f"{name} missing"
            assert str(out / name) in stderr


def test_nodes_do_not_outlive_an_up_that_is_killed_outright(tmp_path):
    """Each node runs in its own session (a terminal's Ctrl-C reaches only `up`); killed with
    SIGKILL, `up` cannot stop them, so each gets SIGTERM from the kernel when `up` dies."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "up", "--duration", "0", "--no-view", "--no-record",
         "--out", str(tmp_path / "out"), "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    streaming = threading.Event()
    try:
        deadline = time.monotonic() + 60
        children: list[str] = []
        while time.monotonic() < deadline and len(children) < 4:  # router, alarms, monitor, sim
            children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
            time.sleep(0.2)
        assert len(children) == 4, children
        # The simulator past its start-up, streaming (a node killed while it still waits for its
        # router, or drains to a router that died with `up`, takes up to its drain timeout).
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/gb1/accel", lambda sample: streaming.set())
            assert streaming.wait(120), "the simulator never streamed"
    finally:
        proc.kill()
        proc.wait()

    def running(pid: str) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
        except FileNotFoundError:
            return False

    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(map(running, children)):
        time.sleep(0.1)
    left = [(pid, Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()) for pid in children
            if running(pid)]
    for pid, _ in left:  # no leak even when the test fails
        subprocess.run(["kill", "-9", pid])
    assert not left, f"nodes still running after `up` was killed: {left}"
