"""Node logs by convention: every line a node writes to stderr time-stamped, --log-level filters
them, Zenoh's own log is on (its warnings visible), no progress bar off a terminal. The nodes run
as real subprocesses."""

from __future__ import annotations

import io
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from services.logs import StampedStream, progress_enabled, unstamped
from services.nodes.up import NodeProcess, free_port

STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z ")
ZENOH_STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d+Z +(WARN|INFO|DEBUG|ERROR|TRACE) ")


def test_stamped_stream_stamps_whole_lines_and_filters_by_level():
    out = io.StringIO()
    s = StampedStream(out, "warn")
    s.write("gearmon monitor m: gb1: learning")
    s.write(" the baseline\ngearmon monitor m: warning: a gap\ngearmon monitor: error: bad\npartial")
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and all(STAMP.match(line) for line in lines)
    assert [unstamped(line) for line in lines] == ["gearmon monitor m: warning: a gap", "gearmon monitor: error: bad"]
    s.level = "info"
    s.write(" line\n")
    assert unstamped(out.getvalue().splitlines()[-1]) == "partial line"
    assert not progress_enabled(out)


class Lines:
    """The stderr lines of a node (a real subprocess), collected as they come."""

    def __init__(self, *args: str):
        self.node = NodeProcess(*args, stderr=subprocess.PIPE)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.node.proc.stderr:
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hit = next((line for line in list(self.lines) if re.search(pattern, line)), None)
            if hit is not None:
                return hit
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r} within {timeout} s: {self.lines[-20:]}")

    def stop(self) -> list[str]:
        self.node.stop(15)
        self._reader.join(5)
        return [line for line in self.lines if line.strip()]


def test_zenoh_s_tls_warnings_reach_the_node_s_log_every_line_stamped(tmp_path):
    """A router with mutual TLS refuses a client without a certificate: Zenoh's warning is in the
    router's stderr at the default level, and every line there has its time stamp."""
    import json

    import zenoh

    deploy = Path(__file__).resolve().parents[1] / "deploy"
    subprocess.run([sys.executable, str(deploy / "make_certs.py"), str(tmp_path / "certs"), "router", "sim"],
                   check=True, timeout=60, capture_output=True)
    port = free_port()
    certs = tmp_path / "certs"
    (tmp_path / "router.json5").write_text(json.dumps({
        "mode": "router", "listen": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {"root_ca_certificate": str(certs / "ca.pem"),
                                       "listen_certificate": str(certs / "router.pem"),
                                       "listen_private_key": str(certs / "router.key"), "enable_mtls": True}}}}))
    router = Lines("router", "--zenoh-config", str(tmp_path / "router.json5"))
    try:
        router.wait_for("listening on tls/")
        client = zenoh.Config()
        for key, value in [("mode", "client"), ("connect/endpoints", [f"tls/127.0.0.1:{port}"]),
                           ("connect/timeout_ms", 2000), ("scouting/multicast/enabled", False),
                           ("transport/link/tls/root_ca_certificate", str(certs / "ca.pem"))]:
            client.insert_json5(key, json.dumps(value))
        with pytest.raises(zenoh.ZError):
            zenoh.open(client)  # no client certificate
        warning = router.wait_for(r"WARN .*zenoh_link_tls")
    finally:
        lines = router.stop()
    assert ZENOH_STAMP.match(warning), warning
    for line in lines:
        assert STAMP.match(line) or ZENOH_STAMP.match(line), line


def test_log_level_error_keeps_only_errors_and_debug_shows_zenoh_s_own_lines(tmp_path):
    port = free_port()  # nothing listens there: the monitor waits, and says so at info
    where = ("--connect", f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"))
    quiet = Lines("monitor", *where, "--log-level", "error")
    normal = Lines("monitor", *where)
    chatty = Lines("monitor", *where, "--log-level", "debug")
    try:
        normal.wait_for("waiting for the router")
        chatty.wait_for("waiting for the router")
        line = chatty.wait_for(r"DEBUG .*zenoh")
        assert ZENOH_STAMP.match(line) and "\x1b[" not in line  # no colour codes into a pipe
    finally:
        for node in (quiet, normal, chatty):
            node.stop()
    assert not quiet.lines, quiet.lines  # the info lines were there to be shown (normal has them)
    assert not any(re.search(r"DEBUG|INFO", line) for line in normal.lines), normal.lines


def test_a_bad_log_level_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, "-m", "services.cli", "sim", "--log-level", "loud"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--log-level" in proc.stderr
