"""A bad argument, config file or output path: one clear line naming what is wrong, a non-zero exit,
and nothing half-started — no process left behind, no file written.

Each command runs in its own process group and an empty working directory; afterwards the group
must be empty and the directory too.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from services.logs import unstamped
from test_reliability_harness import GEARMON, wait_for


def group_members(pgid: int) -> list[int]:
    members = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                members.append(int(entry))
    return members


def start_in_own_group(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([*GEARMON, *args], cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(proc: subprocess.Popen, args: list[str], timeout: float = 60.0) -> tuple[int, str, list[int]]:
    """Wait for gearmon; its exit code, stderr and the processes of its group still alive after it."""
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"gearmon {' '.join(args)} did not exit within {timeout} s (a hang, not an error)")
    wait_for(lambda: not group_members(proc.pid), timeout=2.0)
    stray = group_members(proc.pid)
    for pid in stray:
        os.kill(pid, signal.SIGKILL)
    return proc.returncode, err, stray


@pytest.fixture()
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def tiny_recording(path: Path) -> Path:
    """A finished recording of 10 accel chunks (a valid input to inspect, analyze, view)."""
    import numpy as np

    from schemas import accel_chunk, keys
    from schemas.recording import channel_spec_for
    from services.recording.writer import RecordingWriter

    writer = RecordingWriter(path)
    for i in range(10):
        writer.write(channel_spec_for(keys.accel("g1")), accel_chunk.encode(i * 308, 30800.0, i * 0.01, np.zeros(308)),
                     log_time=10**18 + i * 10**7, publish_time=i * 10**7)
        writer.flush()
    writer.close()
    return path


# Exit codes, one convention for every command (docs/reliability.md, `gearmon --help`).
USAGE, FAILED = 2, 1


def cases(tmp: Path, busy: int) -> list[tuple[list[str], str, int]]:
    """(arguments, a word the error line must contain, the exit code)."""
    (tmp / "bad.toml").write_text("[sim]\ngearbox = 'g1'\nsped = 2\n")
    (tmp / "broken.toml").write_text("[sim\n")
    (tmp / "unknown-key.toml").write_text("conect = ['tcp/127.0.0.1:7447']\n[sim]\ngearbox = 'g1'\n")
    (tmp / "unknown-table.toml").write_text("[simm]\ngearbox = 'g1'\n")
    (tmp / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (tmp / "folder.toml").mkdir()
    (tmp / "bad.json5").write_text("{ mode: 'router', listen: { endpoints: [ } }\n")
    (tmp / "no-ca.json5").write_text(
        "{ mode: 'client', connect: { endpoints: ['tls/127.0.0.1:7447'] }, "
        "transport: { link: { tls: { root_ca_certificate: 'missing-ca.pem' } } } }\n")
    (tmp / "a-file").write_text("")
    good = tiny_recording(tmp / "good.mcap")
    data = good.read_bytes()
    (tmp / "cut.mcap").write_bytes(data[: len(data) // 2])
    (tmp / "garbage.mcap").write_bytes(bytes(range(256)) * 20)
    out = [
        (["sim"], "--gearbox", USAGE),
        (["sim", "--gearbox", "bad/id"], "gearbox", USAGE),
        (["sim", "--gearbox", "g1", "--speed", "-1"], "speed", USAGE),
        (["sim", "--gearbox", "g1", "--speed", "fast"], "speed", USAGE),
        (["sim", "--gearbox", "g1", "--chunk", "0"], "chunk", USAGE),
        (["sim", "--gearbox", "g1", "--crack", "1.5"], "crack", USAGE),
        (["sim", "--config", str(tmp / "bad.toml")], "sped", USAGE),
        (["sim", "--config", str(tmp / "broken.toml")], "broken.toml", USAGE),
        (["sim", "--config", str(tmp / "missing.toml")], "missing.toml", USAGE),
        (["sim", "--config", str(tmp / "unknown-key.toml")], "'conect'", USAGE),
        (["sim", "--config", str(tmp / "unknown-table.toml")], "[simm]", USAGE),
        (["sim", "--config", str(tmp / "binary.toml")], "binary.toml", USAGE),
        (["sim", "--config", str(tmp / "folder.toml")], "folder.toml", USAGE),
        (["alarms", "--connect", "garbage"], "garbage", USAGE),
        (["alarms", "--connect", "tcp/127.0.0.1:99999"], "tcp/127.0.0.1:99999", USAGE),
        (["alarms", "--connect", "foo/127.0.0.1:7447"], "'foo'", USAGE),
        (["alarms", "--zenoh-config", str(tmp / "no-ca.json5")], "missing-ca.pem", USAGE),
        (["alarms", "--count", "0"], "count", USAGE),
        (["router", "--zenoh-config", str(tmp / "missing.json5")], "missing.json5", USAGE),
        (["router", "--zenoh-config", str(tmp / "bad.json5")], "bad.json5", USAGE),
        (["router", "--listen", f"tcp/127.0.0.1:{busy}"], f"127.0.0.1:{busy}", USAGE),
        (["record"], "out", USAGE),
        (["record", "--out", "run.mcap", "--keys", ""], "key expression", USAGE),
        (["record", "--out", "run.mcap", "--keys", "a//b"], "a//b", USAGE),
        (["record", "--out", "run.mcap", "--keys", "gearmon/#"], "gearmon/#", USAGE),
        (["record", "--out", str(tmp / "no-such-dir" / "run.mcap")], "run.mcap", FAILED),
        (["record", "--out", "/dev/full"], "/dev/full", FAILED),
        (["recover", str(tmp / "missing.mcap"), str(tmp / "fixed.mcap")], "missing.mcap", USAGE),
        (["inspect", str(tmp / "cut.mcap")], "truncated", USAGE),
        (["inspect", str(tmp / "garbage.mcap")], "garbage.mcap", USAGE),
        (["analyze", str(tmp / "cut.mcap")], "truncated", USAGE),
        (["analyze", str(tmp / "garbage.mcap")], "garbage.mcap", USAGE),
        (["view", str(good), "--save", "/dev/full"], "/dev/full", FAILED),
        (["up", "--listen", f"tcp/127.0.0.1:{busy}", "--no-view", "--out", "out"], f"127.0.0.1:{busy}", USAGE),
        (["up", "--speed", "0", "--out", "out"], "speed", USAGE),
        (["up", "--gearbox", "a b", "--out", "out"], "'a b'", USAGE),
        (["up", "--out", str(tmp / "a-file")], "a-file", FAILED),
    ]
    out += [
        (["monitor", "--window", "0"], "window", USAGE),
        (["monitor", "--baseline", str(tmp / "missing-baseline.json")], "missing-baseline.json", USAGE),
        (["monitor", "--features", "nonsense"], "nonsense", USAGE),
        (["replay", str(tmp / "missing.mcap")], "missing.mcap", USAGE),
    ]
    return out


@pytest.mark.slow
def test_bad_arguments_give_one_clear_line_and_leave_nothing(tmp_path, busy_port):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    failures = []
    # All at once (each in its own process group and directory): start-up dominates, not the work.
    runs = []
    for i, (args, word, expected) in enumerate(cases(inputs, busy_port)):
        cwd = tmp_path / f"run-{i}"
        cwd.mkdir()
        runs.append((args, word, expected, cwd, start_in_own_group(args, cwd)))
    for args, word, expected, cwd, proc in runs:
        code, err, stray = finish(proc, args)
        lines = [line for line in err.splitlines() if line.strip()]
        problems = []
        if code != expected:
            problems.append(f"exit code {code}, not {expected}")
        if len(lines) != 1 or "Traceback" in err:
            problems.append(f"{len(lines)} lines of stderr")
        elif word not in lines[0]:
            problems.append(f"the line does not name {word!r}")
        if stray:
            problems.append(f"processes left running: {stray}")
        if any(cwd.iterdir()):
            problems.append(f"files left: {sorted(p.name for p in cwd.iterdir())}")
        if problems:
            failures.append(f"gearmon {' '.join(args)}: {', '.join(problems)}\n    {err.strip()[-400:]}")
    assert not (inputs / "fixed.mcap").exists()
    assert not failures, "\n".join(failures)


@pytest.mark.slow
def test_a_node_waiting_for_its_router_says_so_again_and_again(tmp_path):
    """Nothing listens on the port: the node waits (it may start before its router), and says so
    on stderr after 2 s and every 10 s after, instead of hanging silently."""
    from test_reliability_harness import free_port

    port = free_port()
    proc = start_in_own_group(["alarms", "--connect", f"tcp/127.0.0.1:{port}"], tmp_path)
    lines: list[str] = []
    started = time.monotonic()
    try:
        while len(lines) < 2 and time.monotonic() - started < 30:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append((time.monotonic() - started, unstamped(line.strip())))
    finally:
        proc.send_signal(signal.SIGINT)
        code, _, stray = finish(proc, ["alarms"])
    assert len(lines) == 2, lines
    for _, text in lines:
        assert text.startswith("gearmon alarms: waiting for the router at tcp/127.0.0.1:") and str(port) in text
    (first, _), (second, _) = lines
    assert first < 10 and 5 < second - first < 20, lines
    assert code == 130 and not stray


@pytest.mark.slow
def test_a_reader_that_goes_away_ends_no_command_in_a_traceback(tmp_path):
    """`gearmon params | head -1`: stdout's reader closes early; every command's help, and the
    commands that print much, stop quietly (exit 141, as if killed by SIGPIPE, or 0 if all was written)."""
    from services.cli import COMMANDS

    runs = [[name, "--help"] for name in COMMANDS] + [["--help"], ["params"], ["params", "--json"], ["modes"],
                                                       ["inspect", str(tiny_recording(tmp_path / "r.mcap"))]]
    started = []
    for args in runs:  # all at once: start-up dominates
        read, write = os.pipe()
        os.close(read)  # the reader is gone before the first byte
        started.append((args, subprocess.Popen([*GEARMON, *args], stdout=write, stderr=subprocess.PIPE, text=True,
                                               cwd=tmp_path)))
        os.close(write)
    failures = []
    for args, proc in started:
        _, err = proc.communicate(timeout=120)
        if "Traceback" in err or proc.returncode not in (0, 141):
            failures.append(f"gearmon {' '.join(args)}: exit {proc.returncode}\n{err[-300:]}")
    assert not failures, "\n".join(failures)


def test_up_says_on_its_own_stderr_why_a_node_stopped(tmp_path):
    """The recorder cannot write its file (a folder is in the way): `up` names the node, its exit
    code and the node's own error line, not only "see nodes.log"."""
    from test_reliability_harness import free_port

    out = tmp_path / "out"
    (out / "gearmon.mcap").mkdir(parents=True)
    proc = start_in_own_group(["up", "--out", str(out), "--no-view", "--duration", "60",
                               "--listen", f"tcp/127.0.0.1:{free_port()}"], tmp_path)
    code, err, stray = finish(proc, ["up"])
    assert code == 1 and not stray, err
    assert "`gearmon record` exited with code 1: gearmon record: error: cannot write" in err, err
    assert "gearmon.mcap: Is a directory" in err
