"""The monitor's files: a state dir that fills up mid-run, one that is read-only or a file, and a
--baseline that is empty, broken or not a baseline.

A full state disk used to kill the monitor with an ENOSPC traceback right after it learned its
baseline (so the crack that followed was never alarmed), leaving a .tmp behind; a read-only state
dir or one that is a file was a traceback; a bad --baseline a traceback, and only once a router
was up. Now: monitoring and alarms go on, the failure is one stderr line and a node fault in
every status, no .tmp is left; bad files are one line and exit 2 before any connection.
"""

from __future__ import annotations

import subprocess
import time

import pytest
import zenoh

from schemas import keys
from schemas.messages import Alarm, NodeStatus
from test_reliability_harness import GEARMON, Node, client_config, free_port, on_tmpfs, run_gearmon, tmpfs_available
from test_reliability_harness import stop_leftover_nodes, wait_for  # noqa: F401 - autouse: no node outlives its test


def nowhere() -> list[str]:
    """A --connect where no router listens: a monitor that got past its arguments would wait there."""
    return ["--connect", f"tcp/127.0.0.1:{free_port()}"]


def one_line(result: subprocess.CompletedProcess, *words: str) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "gearmon monitor: error: " in lines[0], lines[0]  # after a time stamp, where the log has one
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


@pytest.mark.parametrize("content", ["", "{", "[1, 2]", '{"features": {"std": {"mu0": "x"}}}', b"\xff\xfe\x00"],
                         ids=["empty", "broken", "a list", "wrong fields", "binary"])
def test_a_bad_baseline_file_is_one_line_and_exit_2_before_any_connection(tmp_path, content):
    path = tmp_path / "baseline.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    started = time.monotonic()
    result = run_gearmon(["monitor", "--baseline", str(path), "--state-dir", str(tmp_path / "state"), *nowhere()],
                         tmp_path, timeout=60)
    line = one_line(result, str(path), "baseline")
    assert not (tmp_path / "state").exists()
    print(f"{line} ({time.monotonic() - started:.1f} s)")


def test_a_baseline_that_is_a_directory_or_missing_is_one_line(tmp_path):
    line = one_line(run_gearmon(["monitor", "--baseline", str(tmp_path), *nowhere()], tmp_path))
    assert "Is a directory" in line, line
    line = one_line(run_gearmon(["monitor", "--baseline", str(tmp_path / "no.json"), *nowhere()], tmp_path))
    assert "no.json" in line, line


def test_a_state_dir_that_is_a_file_or_under_one_is_one_line_and_exit_2(tmp_path):
    afile = tmp_path / "state"
    afile.write_text("not a directory")
    one_line(run_gearmon(["monitor", "--state-dir", str(afile), *nowhere()], tmp_path), str(afile), "not a directory")
    one_line(run_gearmon(["monitor", "--state-dir", str(afile / "sub"), *nowhere()], tmp_path), "cannot create the directory")
    settings = tmp_path / "gearmon.toml"
    settings.write_text(f'[monitor]\nstate_dir = "{afile}"\n')
    one_line(run_gearmon(["monitor", "--config", str(settings), *nowhere()], tmp_path), "not a directory")
    assert afile.read_text() == "not a directory"


def test_a_read_only_state_dir_is_one_line_and_exit_2(tmp_path):
    disk = tmp_path / "disk"
    if not tmpfs_available(disk):
        pytest.skip("needs root and util-linux unshare to mount a small tmpfs")
    result = subprocess.run([*on_tmpfs(disk, "ro"), *GEARMON, "monitor", "--state-dir", str(disk), *nowhere()],
                            capture_output=True, text=True, timeout=60)
    line = one_line(result)
    assert str(disk) in line and "Read-only file system" in line, line


def test_a_state_disk_full_mid_run_is_reported_and_monitoring_and_alarms_go_on(tmp_path):
    disk = tmp_path / "disk"
    if not tmpfs_available(disk):
        pytest.skip("needs root and util-linux unshare to mount a small tmpfs")
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    # The monitor's own tmpfs (1 MB); once the baseline file is there, a filler takes every byte
    # left: the disk is full from right after phase I. The shell passes SIGINT on to the monitor
    # and lists the disk once it has exited.
    script = ('"$@" & pid=$!; trap \'kill -INT $pid\' INT; '
              'while [ ! -e "$0/g1.baseline.json" ] && kill -0 $pid 2>/dev/null; do sleep 0.05; done; '
              'cat /dev/zero > "$0/filler" 2>/dev/null; '
              'wait $pid; code=$?; trap - INT; [ $code -gt 128 ] && { wait $pid; code=$?; }; '
              'echo "exit $code"; ls -A "$0"')
    wrap = [*on_tmpfs(disk, "size=1m"), "sh", "-c", script, str(disk)]
    statuses: list[NodeStatus] = []
    alarms: list[Alarm] = []
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10)
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber(keys.status("g1"), lambda s: statuses.append(
                NodeStatus.model_validate_json(s.payload.to_bytes())))
            session.declare_subscriber(keys.alarm("g1"), lambda s: alarms.append(
                Alarm.model_validate_json(s.payload.to_bytes())))
            monitor = Node(["monitor", "--gearbox", "g1", "--learn", "30", "--state-dir", str(disk), *connect],
                           tmp_path, wrap=wrap).start()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)),
                            30), monitor.stderr()
            with Node(["sim", "--gearbox", "g1", "--crack", "0.2", "--onset", "4", "--duration", "9", "--speed", "2",
                       *connect], tmp_path) as sim:
                assert wait_for(lambda: any(a.transition == "raised" and a.window_end_s > 4.0 for a in alarms), 60), \
                    monitor.stderr()
                assert wait_for(lambda: any(s.node_faults for s in statuses if s.role == "monitor"), 10), statuses[-1:]
                assert sim.wait(60) == 0
            assert monitor.alive(), monitor.stderr()
        assert monitor.stop() == 0, monitor.stderr()
    err = monitor.stderr()
    assert "Traceback" not in err, err
    full = [line for line in err.splitlines() if "No space left on device" in line]
    assert len(full) == 1 and "state not saved: cannot write" in full[0] and str(disk / "g1.") in full[0], err
    mine = [s for s in statuses if s.role == "monitor"]
    faulted = [s for s in mine if s.node_faults]
    assert faulted and all("No space left on device" in s.node_faults[0] for s in faulted)
    assert not any(s.sensor_fault for s in mine)  # the node's fault, not the data's
    assert mine[-1].counters["save_errors"] >= 1 and mine[-1].state == "monitoring"
    # The crack (from 4 s) alarmed; on the disk, the baseline and no leftover .tmp.
    raised = [a for a in alarms if a.transition == "raised" and a.window_end_s > 4.0]
    assert raised
    code, *files = monitor.stdout().splitlines()
    assert code == "exit 0" and "g1.baseline.json" in files, monitor.stdout()
    assert set(files) <= {"g1.baseline.json", "g1.state.json", "filler"}, files
    print(f"state disk full: {mine[-1].counters['save_errors']} failed saves, {len(raised)} alarms raised, "
          f"{mine[-1].counters['windows']} windows; stderr: {full[0]}")
