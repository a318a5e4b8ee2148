"""All-in-one: a router, a simulated gearbox whose crack develops mid-run, a monitor, and the alarms
printed live, plus the recorder and the Rerun viewer (saving to a file) when they are installed.

    gearmon up                      # 40 s: healthy for 10 s, then a 10 % crack; an alarm within seconds
    gearmon up --duration 0         # until Ctrl-C
    gearmon up --file rig.csv --sample-rate 20000 --channel acc_x --baseline acc_x.json --speed 10

With --file, `gearmon ingest` publishes the measurement file in place of the simulator (its
--sample-rate, --channel, --tach-channel; docs/measurements.md), the monitor watches its gearbox
(or each of its channels' gearboxes), and the run ends when the file does (or at --duration).

Every node runs as its own process (`gearmon router`, `gearmon sim`, ...) exactly as in a
deployment, connected through the router on --listen. Ctrl-C stops them all cleanly (SIGINT, in
reverse order) and prints where the outputs are: the monitor's saved baseline and chart state, the
recording and the viewer file under --out.
"""

from __future__ import annotations

import importlib.util
import math
import signal
import socket
import subprocess
import sys
import threading
import time

from schemas import keys
from services.settings import UpConfig
from services.settings.up import add_up_arguments
from services.logs import CurrentStdout, unstamped


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _terminate_with_parent() -> None:
    """In the child, before exec: SIGTERM when the process (thread) that started it dies, so that a
    node outside the terminal's process group cannot outlive an `up` that was killed outright. The
    node then stops as on `docker stop` (a recording is finished). Linux only; elsewhere a no-op."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class NodeProcess:
    """One gearmon node as a subprocess (`python -m services.cli <command> ...`), stopped with SIGINT.

    With a ``log`` (a binary file), the node's stderr is copied into it line by line and its last
    line kept (:attr:`last_line`), so that `up` can say why a node stopped."""

    def __init__(self, command: str, *args: str, stdout=None, stderr=None, env=None, log=None):
        self.command = command
        self.argv = [sys.executable, "-m", "services.cli", command, *map(str, args)]
        self.last_line = ""
        self.proc = subprocess.Popen(
            self.argv, stdout=stdout, stderr=subprocess.PIPE if log is not None else stderr, env=env,
            # Own process group: a Ctrl-C in the terminal reaches `up`, which then stops each node in order.
            start_new_session=True,
            preexec_fn=_terminate_with_parent,
        )
        self._copier = None
        if log is not None:
            self._copier = threading.Thread(target=self._copy, args=(log,), name=f"{command}-stderr", daemon=True)
            self._copier.start()

    _log_lock = threading.Lock()  # the nodes share one log file

    def _copy(self, log) -> None:
        for line in self.proc.stderr:
            with self._log_lock:
                log.write(line)
                log.flush()
            if line.strip():
                self.last_line = unstamped(line.decode(errors="replace").strip())

    def why(self) -> str:
        """The exit code and the last line the node wrote to stderr (once it has exited)."""
        if self._copier is not None:
            self._copier.join(2.0)
        return f"exited with code {self.proc.returncode}" + (f": {self.last_line}" if self.last_line else "")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then wait; SIGKILL only if the node does not stop within ``timeout``."""
        self.interrupt()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return self.proc.returncode

    def wait(self, timeout: float | None = None) -> int:
        return self.proc.wait(timeout)


def wait_for_nodes(endpoint: str, roles: list[str], nodes: list[NodeProcess], timeout: float = 60.0) -> list[str]:
    """Wait until a node of each role shows its liveliness token on the router at ``endpoint``
    (every node declares it once its subscribers are declared: a token seen is a node listening).
    Returns the roles still missing when ``timeout`` passed or one of ``nodes`` exited."""
    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config

    missing = list(roles)
    deadline = time.monotonic() + timeout
    with open_session(zenoh_config(connect=[endpoint]), drain_timeout=0) as session:
        while missing and time.monotonic() < deadline and all(n.alive() for n in nodes):
            for reply in session.liveliness().get(keys.node_token("*", "*"), timeout=1.0):
                if reply.ok is not None:
                    role = str(reply.ok.key_expr).split("/")[2]
                    if role in missing:
                        missing.remove(role)
            if missing:
                time.sleep(0.05)
    return missing


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def wait_for_port(host: str, port: int, timeout: float = 10.0, process: NodeProcess | None = None) -> None:
    """Return once something accepts TCP connections on host:port; raise if it never does."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process is not None and not process.alive():
            raise RuntimeError(f"`gearmon {process.command}` exited with code {process.proc.returncode}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"nothing listening on {host}:{port} after {timeout:g} s")


def tcp_host_port(endpoint: str) -> tuple[str, int]:
    """('127.0.0.1', 7447) from 'tcp/127.0.0.1:7447'."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        raise ValueError(f"endpoint {endpoint!r} must look like tcp/HOST:PORT")
    return host.strip("[]"), int(port)


def configure(parser) -> None:
    add_up_arguments(parser)


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:
        return False


def _alarm_line(text: str) -> str:
    """One line the alarms node printed (an Alarm as JSON) as a person reads it; the text itself if
    it is no alarm."""
    from pydantic import ValidationError

    from schemas.messages import Alarm

    try:
        return Alarm.model_validate_json(text).line()
    except ValidationError:
        return text


class NodeFailed(Exception):
    """A node of `up` exited before it was asked to."""

    def __init__(self, node: NodeProcess):
        super().__init__(node.command)
        self.node = node


def main(config: UpConfig, stop: threading.Event | None = None, out=None, gearboxes: list[str] | None = None) -> int:
    """Run the nodes; ``gearboxes``: the ids a --file's channels publish (see :func:`file_gearboxes`)."""
    stop = stop or threading.Event()
    gearboxes = gearboxes or [config.gearbox]
    watched = gearboxes[0] if len(gearboxes) == 1 else "*"
    out = out or CurrentStdout()  # stdout even once Zenoh's log has moved it
    config.out.mkdir(parents=True, exist_ok=True)
    state_dir = config.out / "state"
    # What every node is given: the router to connect to, and the log level.
    connect = ["--connect", config.listen, "--log-level", config.log_level]
    host, port = tcp_host_port(config.listen)
    speed = "max" if math.isinf(config.speed) else f"{config.speed:g}"
    log = open(config.out / "nodes.log", "ab")
    logged = {"stdout": log, "log": log}
    nodes: list[NodeProcess] = []
    outputs = [f"node logs: {config.out / 'nodes.log'}", f"baseline and chart state: {state_dir}"]

    def say(text: str) -> None:
        print(f"gearmon up: {text}", file=sys.stderr, flush=True)

    failed = None
    try:
        router = NodeProcess("router", "--listen", config.listen, "--log-level", config.log_level, **logged)
        nodes.append(router)
        wait_for_port(host, port, process=router)
        say(f"router on {config.listen}")
        alarms = NodeProcess("alarms", "--gearbox", watched, *connect, stdout=subprocess.PIPE, log=log)
        nodes.append(alarms)
        phase = ("--baseline", config.baseline) if config.baseline is not None else ("--learn", config.learn_windows)
        geometry = [a for k in ("sample_rate", "teeth", "shaft_hz", "window", "window_revs")
                    if getattr(config, k) is not None for a in (f"--{k.replace('_', '-')}", getattr(config, k))]
        nodes.append(NodeProcess(
            "monitor", "--gearbox", watched, *phase, "--state-dir", state_dir,
            *(("--detector", config.detector) if config.detector is not None else ()),
            *geometry, *connect, **logged,
        ))
        if config.record and _available("services.nodes.record"):
            recording = config.out / "gearmon.mcap"
            nodes.append(NodeProcess("record", "--out", recording, *connect, **logged))
            outputs.append(f"recording: {recording} (gearmon inspect {recording})")
        if config.view and _available("services.nodes.view"):
            rrd = config.out / "gearmon.rrd"
            nodes.append(NodeProcess("view", "--save", rrd, *connect, **logged))
            outputs.append(f"viewer file: {rrd} (rerun {rrd})")
        # Every subscriber listening before the first sample is published (the monitor learns its
        # baseline on the first windows: missing them would learn it on later, perhaps cracked, data).
        missing = wait_for_nodes(config.listen, [n.command for n in nodes if n.command != "router"], nodes)
        dead = [n for n in nodes if not n.alive()]
        if dead:
            raise NodeFailed(dead[0])
        if missing:
            say(f"still waiting for {', '.join(missing)} to listen; starting the {'file' if config.file else 'simulator'} anyway")
        if config.file is None:
            source = NodeProcess(
                "sim", "--gearbox", config.gearbox, "--crack", config.crack, "--onset", config.onset,
                "--speed", speed, *connect, **logged,
            )
            say(f"gearbox {config.gearbox}: healthy, then a {config.crack:.0%} crack at {config.onset:g} s "
                f"(sensor time, speed {speed}); phase I on the first {config.learn_windows} windows; alarms below")
        else:
            options = [a for k in ("sample_rate", "tach_channel") if getattr(config, k) is not None
                       for a in (f"--{k.replace('_', '-')}", getattr(config, k))]
            options += [a for c in config.channel or () for a in ("--channel", c)]
            if "gearbox" in config.model_fields_set:
                options += ["--gearbox", config.gearbox]
            source = NodeProcess("ingest", config.file, *options, "--speed", speed, *connect, **logged)
            say(f"{config.file} -> {', '.join(gearboxes)} (speed {speed}); "
                + ("monitored with the given baseline" if config.baseline else
                   f"phase I on the first {config.learn_windows} windows") + "; alarms below")
        nodes.append(source)

        alarm_log = config.out / "alarms.jsonl"
        outputs.append(f"alarms as JSON lines: {alarm_log}")

        def relay() -> None:
            with open(alarm_log, "a") as jsonl:
                for line in alarms.proc.stdout:
                    text = line.decode(errors="replace").strip()
                    jsonl.write(text + "\n")
                    jsonl.flush()
                    out.write(_alarm_line(text) + "\n")
                    out.flush()

        relay_thread = threading.Thread(target=relay, daemon=True)
        relay_thread.start()
        deadline = None if not config.duration else time.monotonic() + config.duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            if config.file is not None and not source.alive() and source.proc.returncode == 0:
                say(f"{config.file} published to its end; stopping")
                break
            dead = [n for n in nodes if not n.alive()]
            if dead:
                raise NodeFailed(dead[0])
            stop.wait(0.2)
    except NodeFailed as exc:
        failed = exc.node
        say(f"`gearmon {failed.command}` {failed.why()}; stopping")
    finally:
        # Producer first, then the monitor (its last status and state), then the observers
        # together (they see everything before them), the router last.
        for group in (["sim", "ingest"], ["monitor"], ["record", "view", "alarms"], ["router"]):
            members = [n for n in nodes if n.command in group]
            for node in members:
                node.interrupt()
            for node in members:
                node.stop()
        log.close()
    say("stopped. Outputs:\n  " + "\n  ".join(outputs))
    if failed is None:
        return 0
    return 2 if failed.proc.returncode == 2 else 1  # a node that refused its settings is a usage error


def run(args) -> int:
    from services.errors import UsageError
    from services.settings import load
    from services.nodes.session import stop_event_on_signals

    if args.duration == 0:
        args.duration = None
        config = load(UpConfig, args, "up").model_copy(update={"duration": None})
    else:
        config = load(UpConfig, args, "up")
    gearboxes = file_gearboxes(config) if config.file is not None else None
    try:
        host, port = tcp_host_port(config.listen)
    except ValueError as exc:
        raise UsageError(f"--listen: {exc}") from None
    # A port already taken would let the readiness check see someone else's listener: refuse at once.
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise UsageError(f"--listen {config.listen}: {exc.strerror}") from None
    if config.out.exists() and not config.out.is_dir():
        sys.stderr.write(f"gearmon up: error: cannot write to --out {config.out}: it is a file, not a folder\n")
        return 1
    try:
        config.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        sys.stderr.write(f"gearmon up: error: cannot write to --out {config.out}: {exc.strerror or exc}\n")
        return 1
    return main(config, stop_event_on_signals(grace=None), gearboxes=gearboxes)


def file_gearboxes(config: UpConfig) -> list[str]:
    """The gearbox ids ingest will publish --file as; a file that cannot be read is a UsageError
    before any node starts."""
    from services.errors import UsageError
    from services.measurements import MeasurementError
    from services.settings import FileSource
    from services.measurements.source import open_source

    try:
        with open_source(FileSource(
            file=config.file, sample_rate=config.sample_rate, channel=config.channel, tach_channel=config.tach_channel,
            gearbox=config.gearbox if "gearbox" in config.model_fields_set else None,
        )) as opened:
            return list(opened.gearboxes)
    except MeasurementError as exc:
        raise UsageError(str(exc)) from None
