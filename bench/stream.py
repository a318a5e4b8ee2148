"""Streaming benchmarks, side by side in one run (medians over repeats, with spread and ratios):

1. payload: the accel chunk (308 float32 samples, 10 ms at 30.8 kHz) as the binary layout of
   schemas/accel_chunk.md vs the same chunk as JSON: bytes and encode + decode time.
2. throughput: the same pre-generated chunks of S gearboxes published as fast as blocking congestion
   control lets them through one router, to (a) a subscriber that does nothing and (b) one
   `gearmon monitor` process. Both at zero loss by construction (BLOCK): every window must come out.
   The monitor's capacity in 30.8 kHz streams = windows per second x 2800 / 30800.
3. real time: N streams paced at 1x (one chunk per stream every 10 ms) into one monitor for a few
   seconds: no gap, no lag growth; beside it the same publisher into a do-nothing subscriber
   (could this machine publish N streams in time at all?).
4. latency: alarms at 1x on streams whose noise level toggles every few windows; latency = time the
   alarm reaches a subscriber minus the time the chunk holding the window's last sample was published,
   beside the same chunk's own latency to a subscriber that does nothing (the floor zenoh and the
   machine set).

Every monitor figure can be taken side by side with another checkout's monitor (`--before DIR`, e.g.
`git archive <commit> | tar -x -C DIR`), interleaved run by run so that both see the same load.

    .venv/bin/python bench/stream.py                 # everything (about 7 minutes)
    .venv/bin/python bench/stream.py --quick         # fewer repeats, shorter runs
    .venv/bin/python bench/stream.py --before /tmp/gearmon-before   # and the older monitor beside it (~12 min)
    .venv/bin/python bench/stream.py --skip throughput latency --realtime-streams 300 350

Pre-generated noise stands in for the simulator (the chunks' content does not change the cost of
windowing, the STD and three charts; the Newmark simulator is not what is measured).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schemas import accel_chunk, keys  # noqa: E402
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_WINDOW  # noqa: E402
from services.nodes.up import NodeProcess, free_port, wait_for_port  # noqa: E402

FS = PAPER_SAMPLE_RATE
CHUNK = 308
WINDOW = PAPER_WINDOW
SIGMA = 0.078  # the healthy STD of the paper's signal


# ------------------------------------------------------------------------------------- payload


def bench_payload(repeats: int, loops: int = 2000) -> dict:
    from schemas.messages import AccelChunk

    samples = np.random.default_rng(0).normal(0, SIGMA, CHUNK).astype(np.float32)
    binary = accel_chunk.encode(123456, FS, 123456 / FS, samples)
    as_json = AccelChunk(first_index=123456, sample_rate=FS, sensor_time_s=123456 / FS,
                         samples=samples.tolist()).model_dump_json().encode()

    def per_call(fn) -> list[float]:
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            for _ in range(loops):
                fn()
            out.append((time.perf_counter() - t) / loops * 1e6)
        return out

    def binary_round_trip():
        accel_chunk.decode(accel_chunk.encode(123456, FS, 123456 / FS, samples)).samples.sum()

    def json_round_trip():
        m = AccelChunk(first_index=123456, sample_rate=FS, sensor_time_s=123456 / FS, samples=samples.tolist())
        np.asarray(AccelChunk.model_validate_json(m.model_dump_json()).samples, dtype=np.float32).sum()

    b, j = [], []
    for _ in range(repeats):  # interleaved so both see the same load
        b += per_call(binary_round_trip)[:1]
        j += per_call(json_round_trip)[:1]
    return {"binary_bytes": len(binary), "json_bytes": len(as_json),
            "binary_us": b, "json_us": j}


# ------------------------------------------------------------------------------- source / sink


def role_source(args) -> int:
    """Publish chunks of S streams, as fast as BLOCK allows (--pace 0) or at --pace x real time."""
    import zenoh

    from services.nodes.session import drain, open_session
    from services.settings.zenoh import zenoh_config

    rng = np.random.default_rng(args.seed)
    learn = args.learn_windows
    period = 12  # windows of signal generated per stream, reused cyclically
    signals = rng.normal(0.0, SIGMA, (args.streams, period * WINDOW)).astype(np.float32)
    if args.toggle:
        # After phase I: the noise level alternates, `toggle` windows up by 6 %, `toggle` windows back.
        gain = np.ones(period)
        for w in range(period):
            if (w // args.toggle) % 2 == 1:
                gain[w] = 1.06
        toggled = signals * np.repeat(gain, WINDOW)[None, :].astype(np.float32)
    publish_log = {}
    with open_session(zenoh_config(connect=[args.connect])) as session:
        pubs = [session.declare_publisher(
            keys.accel(f"gb{s:04d}"), encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
            congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
            for s in range(args.streams)]
        time.sleep(args.settle)
        start = time.monotonic()
        t_first = time.time()
        for k in range(args.chunks):
            first = k * args.chunk
            end = first + args.chunk
            if args.pace > 0:
                delay = start + end / FS / args.pace - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            offset = first % (period * WINDOW)
            window = first // WINDOW
            source = toggled if (args.toggle and window >= learn) else signals
            if offset + args.chunk <= period * WINDOW:
                block = source[:, offset:offset + args.chunk]
            else:
                idx = (np.arange(first, end) % (period * WINDOW))
                block = source[:, idx]
            for s, pub in enumerate(pubs):
                pub.put(accel_chunk.encode(first, FS, first / FS, block[s]))
            if k == 0 and args.prime:
                # Every gearbox seen once, then a pause: a monitor group's members share them out
                # (a new owner waits handover_wait for a predecessor's state) before the run.
                time.sleep(args.prime)
                start += args.prime
            # The chunk holding a window's last sample: remember when it went out.
            if end // WINDOW > first // WINDOW:
                publish_log[end // WINDOW - 1] = time.time()
        t_last = time.time()
        drain(session, 600.0)
    print(json.dumps({"t_first": t_first, "t_last": t_last, "published": args.chunks * args.streams,
                      "window_published_at": publish_log}), flush=True)
    return 0


def role_sink(args) -> int:
    """Count the accel chunks and do nothing else; report the rate."""
    import zenoh

    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config

    expected = args.expected
    count = 0
    t_first = t_last = None
    with open_session(zenoh_config(connect=[args.connect])) as session:
        sub = session.declare_subscriber(f"{keys.ROOT}/*/accel", zenoh.handlers.FifoChannel(4096))
        print("ready", flush=True)
        deadline = time.monotonic() + args.timeout
        while count < expected and time.monotonic() < deadline:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.0005)
                continue
            sample.payload.to_bytes()  # the monitor copies the payload out too
            now = time.perf_counter()
            if t_first is None:
                t_first, cpu_first = now, process_cpu(os.getpid())
            t_last = now
            count += 1
        cpu = process_cpu(os.getpid()) - cpu_first if count else None
        sub.undeclare()
    print(json.dumps({"count": count, "seconds": (t_last - t_first) if count > 1 else None, "cpu_s": cpu}), flush=True)
    return 0


# ----------------------------------------------------------------------------------- harness


def process_cpu(pid: int) -> float:
    """CPU seconds (user + system, every thread) a process has used: less sensitive to the load of
    a shared machine than wall time, which counts the time the process waited for a core."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds per kind of thread: "python" (the node's loop) and zenoh's "rx", "tx", ..."""
    out: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue  # a thread that ended meanwhile
        kind = "python" if name.startswith("python") else name.split("-")[0]
        out[kind] = out.get(kind, 0.0) + (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def py(*argv: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, *argv], stdout=subprocess.PIPE, text=True, **kw)


class Router:
    def __enter__(self):
        port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.node = NodeProcess("router", "--listen", self.endpoint, stderr=subprocess.DEVNULL)
        wait_for_port("127.0.0.1", port, process=self.node)
        return self

    def __exit__(self, *exc):
        self.node.stop()


class Tally:
    """Counts features (one per window) and alarms as they reach this process."""

    def __init__(self, endpoint: str):
        from services.settings.zenoh import zenoh_config
        import zenoh

        self.features = 0
        self.feature_times: list[float] = []
        self.alarms: list[tuple[float, dict]] = []
        self.status: dict[str, dict] = {}
        self._lock = threading.Lock()
        self._session = zenoh.open(zenoh_config(connect=[endpoint]))
        self._subs = [
            self._session.declare_subscriber(f"{keys.ROOT}/*/feature", self._feature),
            self._session.declare_subscriber(f"{keys.ROOT}/*/alarm", self._alarm),
            self._session.declare_subscriber(f"{keys.ROOT}/*/status", self._status),
        ]

    def _feature(self, sample) -> None:
        now = time.time()
        with self._lock:
            self.features += 1
            self.feature_times.append(now)

    def _alarm(self, sample) -> None:
        now = time.time()
        self.alarms.append((now, json.loads(sample.payload.to_bytes())))

    def _status(self, sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        if doc["role"] == "monitor":
            self.status[doc["gearbox"]] = doc

    def wait_features(self, n: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.features >= n:
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._session.close()


def wait_alive(endpoint: str, pattern: str, timeout: float = 30.0, count: int = 1) -> None:
    """Until ``count`` liveliness tokens match ``pattern``."""
    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config

    deadline = time.monotonic() + timeout
    with open_session(zenoh_config(connect=[endpoint])) as session:
        while time.monotonic() < deadline:
            if len(list(session.liveliness().get(pattern, timeout=1.0))) >= count:
                return
            time.sleep(0.1)
    raise RuntimeError(f"fewer than {count} alive on {pattern}")


def source(endpoint: str, streams: int, chunks: int, pace: float = 0.0, toggle: int = 0, learn: int = 30,
           chunk: int = CHUNK, prime: float = 0.0) -> subprocess.Popen:
    return py("--role", "source", "--connect", endpoint, "--streams", str(streams), "--chunks", str(chunks),
              "--chunk", str(chunk), "--prime", str(prime),
              "--pace", str(pace), "--toggle", str(toggle), "--learn-windows", str(learn), "--settle", "1.0")


# A group's members share the gearboxes out after the first chunk of each (handover_wait, 2 s by
# default): the sources of a group's runs pause this long after it.
GROUP_PRIME_S = 3.0


def _prime(prime: float | None, group: int) -> float:
    return (GROUP_PRIME_S if group else 0.0) if prime is None else prime


def trial_raw(streams: int, chunks: int, chunk: int = CHUNK) -> tuple[float, float]:
    """Chunks per second through one router to a do-nothing subscriber, and per CPU second of it."""
    with Router() as router:
        sink = py("--role", "sink", "--connect", router.endpoint, "--expected", str(streams * chunks))
        assert sink.stdout.readline().strip() == "ready"
        src = source(router.endpoint, streams, chunks, chunk=chunk)
        src.communicate(timeout=300)
        result = json.loads(sink.communicate(timeout=300)[0].strip().splitlines()[-1])
    if result["count"] != streams * chunks:
        raise RuntimeError(f"raw: lost messages ({result['count']} of {streams * chunks})")
    return (result["count"] - 1) / result["seconds"], result["count"] / result["cpu_s"]


GROUP = "bench"


def start_monitors(endpoint: str, state_dir: str, learn: int = 5, tree: Path | None = None,
                   group: int = 0) -> list[NodeProcess]:
    """One `gearmon monitor` (``group`` 0), or ``group`` members of the monitor group "bench",
    each with its own state dir under ``state_dir``; from the checkout ``tree`` instead of this
    one when given."""
    # The other checkout's packages first: PYTHONPATH, without `python -m`'s working directory.
    env = None if tree is None else {**os.environ, "PYTHONSAFEPATH": "1", "PYTHONPATH": str(tree)}
    nodes = []
    for i in range(max(group, 1)):
        args = ("--connect", endpoint, "--learn", str(learn), "--state-dir", str(Path(state_dir) / str(i)),
                *(("--group", GROUP) if group else ()))
        nodes.append(NodeProcess("monitor", *args, stderr=subprocess.DEVNULL, env=env))
    wait_alive(endpoint, keys.group_member(GROUP) if group else "gearmon/node/monitor/*", count=len(nodes))
    return nodes


def _cpu(nodes: list[NodeProcess]) -> float:
    return sum(process_cpu(n.proc.pid) for n in nodes)


def _thread_cpu(nodes: list[NodeProcess]) -> dict[str, float]:
    total: dict[str, float] = {}
    for n in nodes:
        for k, v in thread_cpu(n.proc.pid).items():
            total[k] = total.get(k, 0.0) + v
    return total


def trial_monitor(streams: int, chunks: int, chunk: int = CHUNK, tree: Path | None = None,
                  group: int = 0, prime: float | None = None) -> tuple[float, float, dict, dict]:
    """Windows per second out of one monitor (or a group of ``group``) fed as fast as BLOCK allows,
    chunks per CPU second of the monitor processes (idle waits included: they poll), the loss
    counters, and the CPU per chunk (us, all members together) by thread kind after start-up (from
    when every gearbox is two windows into phase II: the first sight of a gearbox and its phase I
    design are one-off costs). ``prime``: the source's pause after the first chunk of every gearbox
    (default: GROUP_PRIME_S for a group, none for one monitor)."""
    windows_per_stream = chunks * chunk // WINDOW
    learn = 5
    with Router() as router, tempfile.TemporaryDirectory() as state:
        tally = Tally(router.endpoint)
        monitors = start_monitors(router.endpoint, state, learn=learn, tree=tree, group=group)
        cpu0 = _cpu(monitors)
        src = source(router.endpoint, streams, chunks, chunk=chunk, prime=_prime(prime, group))
        started, deadline = None, time.monotonic() + 600
        while started is None and time.monotonic() < deadline:
            if tally.features >= streams * (learn + 2):
                started = (tally.features, _thread_cpu(monitors))
            time.sleep(0.01)
        src.communicate(timeout=600)
        ok = tally.wait_features(streams * windows_per_stream, 600)
        cpu, threads1 = _cpu(monitors) - cpu0, _thread_cpu(monitors)
        for monitor in monitors:
            monitor.stop()
        time.sleep(0.3)
        tally.close()
    if not ok:
        raise RuntimeError(f"monitor: {tally.features} of {streams * windows_per_stream} windows")
    times = np.sort(np.array(tally.feature_times))
    # The rate over the steady part: from the first window of the last stream to the last window.
    rate = (len(times) - streams) / (times[-1] - times[streams - 1])
    loss = {k: sum(s["counters"].get(k, 0) for s in tally.status.values()) for k in ("gaps", "rejected", "missed_samples")}
    if started is None:
        raise RuntimeError(f"monitor: the run is too short to measure after start-up ({chunks} chunks)")
    steady_chunks = (tally.features - started[0]) * WINDOW / chunk
    per_chunk = {k: (v - started[1].get(k, 0.0)) / steady_chunks * 1e6 for k, v in threads1.items()}
    return rate, streams * chunks / cpu, loss, per_chunk


def trial_realtime_raw(streams: int, seconds: float) -> dict:
    """N streams at 1x into a do-nothing subscriber: can this machine publish them in time at all?"""
    chunks = int(seconds * FS / CHUNK)
    with Router() as router:
        sink = py("--role", "sink", "--connect", router.endpoint, "--expected", str(streams * chunks))
        assert sink.stdout.readline().strip() == "ready"
        out, _ = source(router.endpoint, streams, chunks, pace=1.0).communicate(timeout=600)
        published = json.loads(out.strip().splitlines()[-1])
        result = json.loads(sink.communicate(timeout=300)[0].strip().splitlines()[-1])
    publish_s, sensor_s = published["t_last"] - published["t_first"], chunks * CHUNK / FS
    return {"streams": streams, "kept_up": result["count"] == streams * chunks and publish_s < 1.05 * sensor_s,
            "publish_s": publish_s, "sensor_s": sensor_s}


def trial_realtime(streams: int, seconds: float, tree: Path | None = None) -> dict:
    """N streams at 1x into one monitor: do windows keep coming out as fast as they go in?"""
    chunks = int(seconds * FS / CHUNK)
    windows_per_stream = chunks * CHUNK // WINDOW
    with Router() as router, tempfile.TemporaryDirectory() as state:
        tally = Tally(router.endpoint)
        (monitor,) = start_monitors(router.endpoint, state, tree=tree)
        src = source(router.endpoint, streams, chunks, pace=1.0)
        out, _ = src.communicate(timeout=600)
        published = json.loads(out.strip().splitlines()[-1])
        ok = tally.wait_features(streams * windows_per_stream, 60)
        done = time.time()
        monitor.stop()
        time.sleep(0.3)
        tally.close()
    loss = {k: sum(s["counters"].get(k, 0) for s in tally.status.values()) for k in ("gaps", "rejected", "missed_samples")}
    publish_s = published["t_last"] - published["t_first"]
    sensor_s = chunks * CHUNK / FS
    return {"streams": streams, "kept_up": ok and publish_s < 1.05 * sensor_s, "all_windows": ok, "windows": tally.features,
            "expected": streams * windows_per_stream,
            "publish_s": publish_s, "sensor_s": sensor_s,
            "drain_after_last_publish_s": done - published["t_last"], **loss}


def trial_raw_latency(streams: int, seconds: float) -> list[float]:
    """The floor under the alarm latency (s): the chunk holding a window's last sample, at a
    subscriber that does nothing but read its header, minus its publication."""
    import struct

    import zenoh

    from services.settings.zenoh import zenoh_config

    chunks = int(seconds * FS / CHUNK)
    arrivals: list[tuple[int, float]] = []
    first_index = struct.Struct("<q")  # schemas/accel_chunk.md: first_index at byte 8

    def arrived(sample) -> None:
        now = time.time()
        first = first_index.unpack_from(sample.payload.to_bytes(), 8)[0]
        end = first + CHUNK
        if end // WINDOW > first // WINDOW:
            arrivals.append((end // WINDOW - 1, now))

    with Router() as router:
        session = zenoh.open(zenoh_config(connect=[router.endpoint]))
        sub = session.declare_subscriber(f"{keys.ROOT}/*/accel", arrived)
        time.sleep(0.5)
        out, _ = source(router.endpoint, streams, chunks, pace=1.0).communicate(timeout=600)
        published = json.loads(out.strip().splitlines()[-1])["window_published_at"]
        time.sleep(0.3)
        sub.undeclare()
        session.close()
    return [t - published[str(w)] for w, t in arrivals if str(w) in published]


def trial_latency(streams: int, seconds: float, toggle: int = 3, tree: Path | None = None,
                  group: int = 0, prime: float | None = None) -> list[float]:
    """Alarm latencies (s): alarm at the subscriber minus publication of the window's last sample
    (one monitor, or a group of ``group``; ``prime`` as in trial_monitor)."""
    chunks = int(seconds * FS / CHUNK)
    with Router() as router, tempfile.TemporaryDirectory() as state:
        tally = Tally(router.endpoint)
        monitors = start_monitors(router.endpoint, state, learn=30, tree=tree, group=group)
        src = source(router.endpoint, streams, chunks, pace=1.0, toggle=toggle, learn=30,
                     prime=_prime(prime, group))
        out, _ = src.communicate(timeout=600)
        published = json.loads(out.strip().splitlines()[-1])["window_published_at"]
        time.sleep(0.5)
        for monitor in monitors:
            monitor.stop()
        tally.close()
    return [t - published[str(a["window_index"])] for t, a in tally.alarms if str(a["window_index"]) in published]


# ------------------------------------------------------------------------------------- report


def spread(values) -> str:
    return f"{statistics.median(values):.4g} ({min(values):.4g}-{max(values):.4g}, n={len(values)})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--role", choices=["source", "sink"], default=None, help=argparse.SUPPRESS)
    p.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    p.add_argument("--streams", type=int, default=200, help="gearboxes in the throughput runs (default 200)")
    p.add_argument("--chunks", type=int, default=300, help="chunks per gearbox in the throughput runs (default 300)")
    p.add_argument("--chunk", type=int, nargs="+", default=[CHUNK, 10 * CHUNK],
                   help=f"samples per chunk in the throughput runs (default {CHUNK} {10 * CHUNK}: 10 and 100 ms)")
    p.add_argument("--pace", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--toggle", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--prime", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--learn-windows", type=int, default=30, help=argparse.SUPPRESS)
    p.add_argument("--settle", type=float, default=1.0, help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--expected", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--timeout", type=float, default=300.0, help=argparse.SUPPRESS)
    p.add_argument("--repeats", type=int, default=3, help="throughput repeats (default 3)")
    p.add_argument("--realtime-streams", type=int, nargs="+", default=None,
                   help="streams in the 1x checks (default: 80 %% of the measured capacity, 150, 200)")
    p.add_argument("--latency-streams", type=int, nargs="+", default=[10, 100], help="streams in the latency runs")
    p.add_argument("--latency-seconds", type=float, default=15.0, help="sensor seconds per latency run")
    p.add_argument("--latency-repeats", type=int, default=3, help="latency runs per number of streams (default 3)")
    p.add_argument("--quick", action="store_true", help="1 repeat, short runs")
    p.add_argument("--skip", nargs="+", default=[], choices=["throughput", "realtime", "latency"],
                   help="parts not to run")
    p.add_argument("--before", type=Path, default=None, metavar="DIR",
                   help="another checkout (e.g. `git archive COMMIT | tar -x -C DIR`) whose monitor runs beside "
                   "this one's in every monitor trial")
    p.add_argument("--json", type=Path, default=None, help="also write the raw results here")
    args = p.parse_args(argv)
    if args.role == "source":
        args.chunk = args.chunk[0]
        return role_source(args)
    if args.role == "sink":
        return role_sink(args)
    if args.quick:
        args.repeats, args.chunks, args.latency_seconds, args.latency_repeats = 1, 150, 8.0, 1
    # The monitors measured: this checkout's, and the other one's beside it.
    trees = {"monitor": None, **({"before": args.before.resolve()} if args.before else {})}
    results: dict = {"load_average_start": os.getloadavg()[0], "before": str(args.before) if args.before else None}

    pay = bench_payload(max(args.repeats, 5))
    results["payload"] = pay
    print(f"payload  binary {pay['binary_bytes']} B vs JSON {pay['json_bytes']} B "
          f"({pay['json_bytes'] / pay['binary_bytes']:.2f}x); encode+decode binary {spread(pay['binary_us'])} us, "
          f"JSON {spread(pay['json_us'])} us "
          f"({statistics.median(pay['json_us']) / statistics.median(pay['binary_us']):.0f}x)", flush=True)

    results["throughput"] = {}
    mon_streams = [175.0]  # without the throughput runs, the 1x checks default to 140, 150, 200
    for chunk in ([] if "throughput" in args.skip else args.chunk):
        chunks = max(1, args.chunks * CHUNK // chunk)  # the same samples whatever the chunk size
        raw, raw_cpu, loads = [], [], []
        mon = {name: {"streams": [], "per_cpu": [], "threads_us": [], "losses": []} for name in trees}
        for r in range(args.repeats):  # interleaved: raw and monitors see the same machine load
            rate, per_cpu = trial_raw(args.streams, chunks, chunk)
            raw.append(rate * chunk / FS)
            raw_cpu.append(per_cpu * chunk / FS)
            line = f"chunk {chunk} run {r + 1}: raw {raw[-1]:.0f} streams ({raw_cpu[-1]:.0f} per CPU s)"
            for name, tree in trees.items():
                rate, per_cpu, loss, threads = trial_monitor(args.streams, chunks, chunk, tree=tree)
                m = mon[name]
                m["streams"].append(rate * WINDOW / FS)
                m["per_cpu"].append(per_cpu * chunk / FS)
                m["threads_us"].append(threads)
                m["losses"].append(loss)
                line += (f"; {name} {m['streams'][-1]:.0f} streams ({m['per_cpu'][-1]:.0f} per CPU s, us/chunk "
                         + " ".join(f"{k} {v:.1f}" for k, v in sorted(threads.items()) if v >= 0.05) + f") loss {loss}")
            loads.append(os.getloadavg()[0])
            print(line + f" (load {loads[-1]:.1f})", flush=True)
        entry = dict(raw_streams=raw, raw_streams_per_cpu=raw_cpu, load=loads)
        print(f"throughput ({args.streams} gearboxes x {chunks} chunks of {chunk}): raw {spread(raw)} streams, "
              f"{spread(raw_cpu)} per CPU s", flush=True)
        for name, m in mon.items():
            m["ratios"] = [a / b for a, b in zip(m["streams"], raw)]
            m["cpu_ratios"] = [a / b for a, b in zip(m["per_cpu"], raw_cpu)]
            m["main_us"] = [t.get("python", 0.0) for t in m["threads_us"]]
            m["zenoh_us"] = [sum(v for k, v in t.items() if k != "python") for t in m["threads_us"]]
            entry[name] = m
            print(f"  {name}: {spread(m['streams'])} streams (/raw {spread(m['ratios'])}), per CPU s "
                  f"{spread(m['per_cpu'])} (/raw {spread(m['cpu_ratios'])}); CPU per chunk after start-up: main thread "
                  f"{spread(m['main_us'])} us, zenoh threads {spread(m['zenoh_us'])} us", flush=True)
        results["throughput"][chunk] = entry
        if chunk == args.chunk[0]:
            mon_streams = mon["monitor"]["streams"]

    results["realtime"] = []
    for n_rt in [] if "realtime" in args.skip else (
            args.realtime_streams or [max(1, int(0.8 * statistics.median(mon_streams))), 150, 200]):
        # Kept up: the publisher was never held back (blocking congestion control would slow it
        # down) and every window came out. The raw check says whether this machine, at its present
        # load, can publish N streams in time at all.
        seconds = 3.0 if args.quick else 6.0
        row = {"streams": n_rt, "raw": trial_realtime_raw(n_rt, seconds), "load": os.getloadavg()[0]}
        for name, tree in trees.items():
            row[name] = trial_realtime(n_rt, seconds, tree=tree)
        results["realtime"].append(row)
        print(f"1x check {n_rt} streams (load {row['load']:.1f}): raw kept up {row['raw']['kept_up']} "
              f"(publishing {row['raw']['publish_s']:.2f} s); "
              + "; ".join(f"{name} kept up {row[name]['kept_up']} (publishing {row[name]['publish_s']:.2f} s, last window "
                          f"{row[name]['drain_after_last_publish_s']:.2f} s after, {row[name]['windows']} of "
                          f"{row[name]['expected']} windows, gaps {row[name]['gaps']})" for name in trees), flush=True)

    def percentiles(values) -> str:
        lat = np.array(values) * 1e3
        if not lat.size:
            return "none"
        return (f"{lat.size} values, p50 {np.percentile(lat, 50):.2f} ms, p90 {np.percentile(lat, 90):.2f} ms, "
                f"p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms")

    results["latency"] = {}
    for n in [] if "latency" in args.skip else args.latency_streams:
        runs = []
        for r in range(args.latency_repeats):  # interleaved, as the throughput runs
            row = {"raw": trial_raw_latency(n, args.latency_seconds)}
            for name, tree in trees.items():
                row[name] = trial_latency(n, args.latency_seconds, tree=tree)
            row["load"] = os.getloadavg()[0]
            runs.append(row)
            print(f"latency {n} streams at 1x, run {r + 1} (load {row['load']:.1f}): raw chunk {percentiles(row['raw'])}; "
                  + "; ".join(f"{name} alarms {percentiles(row[name])}" for name in trees), flush=True)
        results["latency"][n] = runs
        if len(runs) > 1:
            for name in ("raw", *trees):
                p50 = [np.percentile(row[name], 50) * 1e3 for row in runs if row[name]]
                p99 = [np.percentile(row[name], 99) * 1e3 for row in runs if row[name]]
                print(f"  latency {n} streams, {name}: p50 {spread(p50)} ms, p99 {spread(p99)} ms", flush=True)
    results["load_average_end"] = os.getloadavg()[0]
    print(f"load average {results['load_average_start']:.1f} -> {results['load_average_end']:.1f}")
    if args.json:
        args.json.write_text(json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
