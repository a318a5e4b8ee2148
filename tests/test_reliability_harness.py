"""What the reliability, fault and security tests share: gearmon nodes run as real subprocesses,
the sockets a process holds (read from /proc, no psutil), private network namespaces.

Holds no tests itself. Nodes are stopped with SIGINT like an operator's Ctrl-C, and killed only if
they do not stop in time, which the caller sees as a failure.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The console script users run (beside this interpreter); `python -m services.cli` where it is absent.
_SCRIPT = Path(sys.executable).with_name("gearmon")
GEARMON = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "services.cli"]

# Run as `python -c NETNS_EXEC new|<pid> argv...`: enter a fresh network namespace (or the one of
# process <pid>), bring its loopback up, exec argv. Root only; nothing but the standard library.
NETNS_EXEC = r"""
import ctypes, fcntl, os, socket, struct, sys
libc = ctypes.CDLL(None, use_errno=True)
CLONE_NEWNET = 0x40000000
where, argv = sys.argv[1], sys.argv[2:]
if where == "new":
    ok = libc.unshare(CLONE_NEWNET) == 0
else:
    fd = os.open(f"/proc/{where}/ns/net", os.O_RDONLY)
    ok = libc.setns(fd, CLONE_NEWNET) == 0
if not ok:
    sys.exit(f"netns: {os.strerror(ctypes.get_errno())}")
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
fcntl.ioctl(s, 0x8914, struct.pack("16sh22x", b"lo", 0x1 | 0x8 | 0x40))  # SIOCSIFFLAGS: UP|LOOPBACK|RUNNING
s.close()
os.execv(argv[0], argv)
"""


def netns_available() -> bool:
    """Whether this process may create network namespaces (root, not forbidden by a sandbox)."""
    try:
        result = subprocess.run([*in_netns("new"), "/bin/true"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return result.returncode == 0


def in_netns(where: str | int) -> list[str]:
    """A command prefix: run in a fresh network namespace (``where="new"``) or in that of process ``where``."""
    return [sys.executable, "-c", NETNS_EXEC, str(where)]


def on_tmpfs(directory: Path, options: str) -> list[str]:
    """A command prefix: run with a tmpfs mounted (``mount -o options``) on ``directory``, in a private
    mount namespace so the mount is gone with the process. Root and util-linux ``unshare`` needed."""
    script = 'mount -t tmpfs -o "$0" tmpfs "$1" && shift && exec "$@"'
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, options, str(directory)]


def tmpfs_available(directory: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    directory.mkdir(parents=True, exist_ok=True)
    result = subprocess.run([*on_tmpfs(directory, "size=64k"), "true"], capture_output=True, timeout=10)
    return result.returncode == 0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client_config(port: int) -> "zenoh.Config":
    """A zenoh client of the router on 127.0.0.1:``port``, scouting off: the tests' own session."""
    import json

    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def wait_for(predicate, timeout: float = 10.0, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())


@dataclass(frozen=True)
class Listener:
    proto: str  # "tcp" (listening) or "udp" (bound)
    address: str
    port: int


def _decode_address(hex_addr: str) -> tuple[str, int]:
    host, port = hex_addr.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        addr = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # /proc prints IPv6 as four host-order 32-bit words
        words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
        addr = socket.inet_ntop(socket.AF_INET6, words)
    return addr, int(port, 16)


def process_tree(pid: int) -> list[int]:
    """``pid`` and all its descendants that are alive now."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    tree, todo = [], [pid]
    while todo:
        p = todo.pop()
        tree.append(p)
        todo.extend(children.get(p, []))
    return tree


def _sockets(pid: int):
    """(proto, state, local (addr, port), remote (addr, port)) of every inet socket of ``pid`` and its
    descendants, read from /proc."""
    for p in process_tree(pid):
        try:
            inodes = set()
            for fd in os.listdir(f"/proc/{p}/fd"):
                with contextlib.suppress(OSError):
                    link = os.readlink(f"/proc/{p}/fd/{fd}")
                    if link.startswith("socket:["):
                        inodes.add(link[8:-1])
        except OSError:
            continue
        for proto in ("tcp", "tcp6", "udp", "udp6"):
            with contextlib.suppress(OSError):
                for line in Path(f"/proc/{p}/net/{proto}").read_text().splitlines()[1:]:
                    fields = line.split()
                    if fields[9] in inodes:
                        yield proto[:3], fields[3], _decode_address(fields[1]), _decode_address(fields[2])


def listeners(pid: int) -> set[Listener]:
    """TCP sockets listening (state 0A) and UDP sockets bound by ``pid`` and its descendants."""
    return {Listener(proto, *local) for proto, state, local, _ in _sockets(pid) if proto == "udp" or state == "0A"}


def connected_to(pid: int, port: int) -> bool:
    """Whether ``pid`` (or a descendant) has an established TCP connection to ``port``."""
    return any(proto == "tcp" and state == "01" and remote[1] == port for proto, state, _, remote in _sockets(pid))


_STARTED: list["Node"] = []


@pytest.fixture(autouse=True)
def stop_leftover_nodes():
    """After each test, stop every node it started and did not stop (a failed assertion skips the
    test's own stop): no node outlives its test. Imported by each test module that starts nodes."""
    yield
    while _STARTED:
        node = _STARTED.pop()
        if node.alive():
            node.stop(timeout=5.0)


class Node:
    """A gearmon node as a subprocess: ``with Node(["sim", "--gearbox", "g1"], tmp_path) as sim: ...``.

    stdout and stderr go to files under ``workdir`` (never a pipe that could fill and block the node).
    """

    def __init__(self, args: list[str], workdir: Path, name: str | None = None, netns: str | int | None = None,
                 wrap: list[str] | None = None, env: dict | None = None):
        self.args = list(args)
        self.name = name or args[0]
        self.workdir = Path(workdir)
        self.stdout_path = self.workdir / f"{self.name}.stdout"
        self.stderr_path = self.workdir / f"{self.name}.stderr"
        prefix = list(wrap or []) + (in_netns(netns) if netns is not None else [])
        self.argv = [*prefix, *GEARMON, *self.args]
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.proc: subprocess.Popen | None = None

    def start(self) -> "Node":
        self.workdir.mkdir(parents=True, exist_ok=True)
        with open(self.stdout_path, "ab") as out, open(self.stderr_path, "ab") as err:
            self.proc = subprocess.Popen(self.argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                         cwd=self.workdir, env=self.env)
        _STARTED.append(self)
        return self

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace") if self.stdout_path.exists() else ""

    def signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then wait; SIGKILL if it has not stopped (returned code is then -9)."""
        if self.proc is None:
            return 0
        self.signal(signal.SIGINT)
        code = self.wait(timeout)
        if code is None:
            self.proc.kill()
            code = self.proc.wait(10)
        return code

    def __enter__(self) -> "Node":
        # A node already started (``with Node(...).start():``) is not started a second time: the
        # first process would be left running, its handle overwritten.
        return self if self.proc is not None else self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def run_gearmon(args: list[str], cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """One gearmon command run to completion."""
    return subprocess.run([*GEARMON, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})



class Traffic:
    """Everything the router delivers on ``gearmon/**``, counted from before the first sample, so
    that a test can wait until a recorder or a viewer has received all of it (their statuses count
    what they received) instead of sleeping "long enough".

    Subscribe (construct) before the nodes whose traffic is counted start publishing."""

    def __init__(self, session):
        import threading

        from schemas.messages import NodeStatus

        self._lock = threading.Lock()
        self._status = NodeStatus
        self.seen: dict[str, int] = {}  # key -> messages, the recorder's own statuses left out
        self.statuses: list = []  # every NodeStatus, in arrival order
        self._subscriber = session.declare_subscriber("gearmon/**", self._on_sample)

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        status = None
        if key.endswith("/status"):
            try:
                status = self._status.model_validate_json(sample.payload.to_bytes())
            except ValueError:
                pass
        with self._lock:
            if status is not None:
                self.statuses.append(status)
            if status is None or status.role != "record":  # the recorder does not receive its own
                self.seen[key] = self.seen.get(key, 0) + 1

    def count(self, prefix: str = "gearmon/") -> int:
        with self._lock:
            return sum(n for key, n in self.seen.items() if key.startswith(prefix))

    def last(self, role: str, gearbox: str | None = None):
        with self._lock:
            mine = [s for s in self.statuses if s.role == role and (gearbox is None or s.gearbox == gearbox)]
        return mine[-1] if mine else None

    def recorder_has_all(self, gearbox: str | None = None, timeout: float = 60.0) -> bool:
        """Wait until a recorder's status says it received at least every message seen so far: of
        ``gearbox`` (its status counts the messages of the gearbox's keys), or of every key."""
        if gearbox is None:
            target, counter = self.count(), "messages_received"
        else:
            target, counter = self.count(f"gearmon/{gearbox}/"), "messages"
        return wait_for(lambda: (s := self.last("record", gearbox)) is not None
                        and s.counters.get(counter, 0) >= target, timeout)

    def viewer_has_all(self, gearbox: str, timeout: float = 60.0) -> bool:
        """Wait until a viewer's status says it was offered at least every message of ``gearbox``
        seen so far (its own statuses reach it too, at once: never fewer than here)."""
        target = self.count(f"gearmon/{gearbox}/")
        offered = lambda s: sum(s.counters.get(k, 0) for k in ("accepted", "dropped_raw", "dropped_events"))  # noqa: E731
        return wait_for(lambda: (s := self.last("view", gearbox)) is not None and offered(s) >= target, timeout)

    def close(self) -> None:
        self._subscriber.undeclare()
