"""Structure-aware fuzzing of the live nodes over real Zenoh: monitor, recorder, viewer (--save)
and alarm printer, as subprocesses behind a router, take a good stream (one gearbox, healthy then
cracked) with more than 100 000 hostile messages interleaved at random: mutated valid accel
chunks, tach and status messages, forged features, chart points and alarms, garbage, and odd keys
(a newline or a space in the gearbox id, unicode, 200-character ids, deep keys).

The viewer watches the good gearbox only (see run()). Every node must survive it all (alive, no traceback, exit 0 on SIGINT) and the good stream's
alarms must be exactly those of a clean run of the same good stream. On the good gearbox's own
keys only messages the monitor must reject are sent (chunks that do not decode, invalid tach
and status), so that its windows are untouched by design; every other gearbox also
gets decodable chunks far ahead, stale, at another sample rate, empty or big.
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
import zenoh

from schemas import accel_chunk
from schemas.messages import Alarm, ChartPoint, FeatureSample, NodeStatus, Tach
from test_reliability_harness import Node, Traffic, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

FS, CHUNK, WINDOW, LEARN = 30800.0, 308, 2800, 20
GOOD = "good"
GOOD_SECONDS, ONSET_S = 8.0, 4.0
FUZZ_MESSAGES = 100_000
ODD_GEARBOXES = 150  # distinct hostile ids: enough to exercise every path, not a flood of gearboxes


def good_stream(seed: int = 7):
    """(first index, samples, tach pulses) of the good gearbox: N(0, 0.078) noise, its spread up by
    30 % from ONSET_S (a machine fault for a std chart), one tach pulse every 1 400 samples."""
    rng = np.random.default_rng(seed)
    total = round(GOOD_SECONDS * FS)
    signal = rng.normal(0.0, 0.078, total)
    onset = round(ONSET_S * FS)
    signal[onset:] *= 1.3
    for first in range(0, total, CHUNK):
        pulses = [i for i in range(-(-first // 1400) * 1400, first + CHUNK, 1400) if i < total]
        yield first, signal[first:first + CHUNK].astype(np.float32), pulses


def tach_payload(gearbox: str, first: int, n: int, pulses: list[int]) -> bytes:
    return Tach(gearbox=gearbox, sample_rate=FS, block_start_index=first, block_end_index=first + n,
                pulse_indices=pulses).model_dump_json().encode()


class Fuzzer:
    """Hostile (key, payload) pairs, each built from a valid message of its kind and then mutated."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        rng = self.rng
        self.good_end = 0  # where the good stream is: indices before it are stale for the monitor
        odd = ["x\n", "gb1\n", "a b", "ünïcødé", "日本", "g" * 65, "g" * 200, "node", "tab\tid", "\r", "-",
               "..", "a.b-c_d", "UPPER", "0", "emoji\U0001f600"]
        self.gearboxes = odd + [f"fz-{i}" for i in range(ODD_GEARBOXES - len(odd))]
        self.sent: dict[str, int] = {}

    def _gearbox(self) -> str:
        return self.gearboxes[int(self.rng.integers(len(self.gearboxes)))]

    def _chunk(self, first: int, n: int | None = None, rate: float = FS) -> bytes:
        n = int(self.rng.integers(1, 200)) if n is None else n
        return accel_chunk.encode(first, rate, first / FS, self.rng.normal(0.0, 0.078, n))

    # --- mutations of a valid accel chunk
    def bad_accel_for_good(self) -> bytes:
        """Only what does not decode: the good windows cannot change. (A decodable chunk, even one
        the monitor rejects for a NaN, carries an index, and an index ahead is a gap.)"""
        rng = self.rng
        good = bytearray(self._chunk(self.good_end + CHUNK * int(rng.integers(1, 50))))
        kind = int(rng.choice([0, 1, 2, 3, 5, 6, 7]))
        if kind == 0:  # bad magic
            good[:4] = rng.bytes(4)
        elif kind == 1:  # truncated or extended
            return bytes(good[: int(rng.integers(0, len(good)))]) if rng.random() < 0.5 else bytes(good) + rng.bytes(3)
        elif kind == 2:  # another schema version
            struct.pack_into("<H", good, 4, int(rng.integers(2, 65535)))
        elif kind == 3:  # n_samples lies
            struct.pack_into("<I", good, 32, int(rng.integers(0, 2**32)))
        elif kind == 4:  # a non-finite sample somewhere
            values = np.frombuffer(good, "<f4", offset=accel_chunk.HEADER_SIZE).copy()
            values[int(rng.integers(values.size))] = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
            good[accel_chunk.HEADER_SIZE:] = values.tobytes()
        elif kind == 5:  # an impossible sample rate
            struct.pack_into("<d", good, 16, [0.0, -FS, math.nan, math.inf][int(rng.integers(4))])
        elif kind == 6:  # a good header on too few bytes
            return bytes(good[: accel_chunk.HEADER_SIZE + int(rng.integers(0, 4))])
        else:  # a negative index
            struct.pack_into("<q", good, 8, -int(rng.integers(1, 2**62)))
        try:  # by chance still a chunk (units of random ASCII, a lie that tells the truth): break it
            accel_chunk.decode(bytes(good))
            good[:4] = b"GMAX"
        except accel_chunk.ChunkDecodeError:
            pass
        return bytes(good)

    def accel_for_other(self) -> bytes:
        """Anything a sensor could send, sane or not, for a gearbox other than the good one."""
        rng = self.rng
        kind = int(rng.integers(6))
        if kind == 0:
            if rng.random() < 0.2:  # a non-finite sample somewhere
                values = rng.normal(0.0, 0.078, CHUNK).astype(np.float32)
                values[int(rng.integers(CHUNK))] = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
                return accel_chunk.encode(CHUNK * int(rng.integers(0, 100)), FS, 0.0, values)
            if rng.random() < 0.5:  # another sample rate, or a stale chunk: a resynchronisation
                return self._chunk(int(rng.integers(0, 10**5)), n=int(rng.integers(1, CHUNK + 1)),
                                   rate=[25600.0, 61600.0, FS][int(rng.integers(3))])
            return self.bad_accel_for_good()
        if kind == 1:  # far ahead, up to the top of int64
            return self._chunk(int(rng.integers(0, 2**63 - 10**6)))
        if kind == 2:  # empty chunk, one sample, now and then a big one
            return self._chunk(int(rng.integers(0, 10**6)), n=int(rng.choice([0, 1, 5000], p=[0.45, 0.45, 0.1])))
        if kind == 3:  # a plausible stream start
            return self._chunk(CHUNK * int(rng.integers(0, 100)), n=CHUNK)
        if kind == 4:  # huge finite samples (a saturated sensor)
            return accel_chunk.encode(0, FS, 0.0, np.full(CHUNK, np.float32(3e38)) * rng.choice([-1, 1], CHUNK))
        return rng.bytes(int(rng.integers(0, 400)))

    # --- mutations of valid JSON messages
    def _mutate_json(self, doc: dict, must_fail: bool = False) -> bytes:
        """``doc`` broken in one of nine ways; with ``must_fail`` only in those no schema accepts."""
        rng = self.rng
        doc = dict(doc)
        field = list(doc)[int(rng.integers(len(doc)))]
        kind = int(rng.choice([3, 4, 6, 7])) if must_fail else int(rng.integers(9))
        if kind == 0:
            del doc[field]
        elif kind == 1:
            doc[field] = [None, "", "x" * 300, -1, 2**70, 1e308, [], {}, True][int(rng.integers(9))]
        elif kind == 2:
            doc["unexpected"] = 1
        elif kind == 3:
            doc["schema_version"] = int(rng.integers(2, 100))
        elif kind == 4:
            text = json.dumps(doc).encode()
            return text[: int(rng.integers(0, len(text)))]
        elif kind == 5:
            return json.dumps(doc).replace("1", "NaN", 1).encode()
        elif kind == 6:
            return json.dumps([doc]).encode()
        elif kind == 7:
            return b"\xff\xfe" + json.dumps(doc).encode()
        else:
            doc[field] = "\n\u2028\U0001f600" * 20
        return json.dumps(doc).encode()

    def tach(self, gearbox: str, valid: bool) -> bytes:
        rng = self.rng
        first = int(rng.integers(0, 10**7))
        n = int(rng.integers(1, 5000))
        pulses = sorted(int(p) for p in rng.integers(first, first + n, int(rng.integers(0, 50))))
        doc = {"schema_version": 1, "gearbox": gearbox, "sample_rate": FS, "block_start_index": first,
               "block_end_index": first + n, "pulse_indices": pulses}
        if valid and rng.random() < 0.5:
            if rng.random() < 0.05:  # many pulses, far ahead
                doc["pulse_indices"] = list(range(first + 10**9, first + 10**9 + 4000, 2))
            return json.dumps(doc).encode()
        return self._mutate_json(doc, must_fail=not valid)

    # Valid messages of each kind (validated once), mutated per use.
    TEMPLATES = {
        "status": NodeStatus(gearbox="g", node="fuzz-0", role="sim", state="running", counters={"chunks": 1},
                             wall_time_s=1.7e9),
        "feature": FeatureSample(gearbox="g", window_index=1, window_start_index=2800, window_start_s=0.0909,
                                 window_end_s=0.1818, phase="monitoring", values={"std": 0.08}),
        "chart/ewma": ChartPoint(gearbox="g", chart="ewma", feature="std", window_index=1, window_start_s=0.0909,
                                 window_end_s=0.1818, x=0.08, statistic=0.08, cl=0.078, ucl=0.079, lcl=0.077,
                                 out_of_control=True, direction="above"),
        "alarm": Alarm(gearbox="g", chart="ewma", feature="std", window_index=1, window_start_s=0.0909,
                       window_end_s=0.1818, statistic=0.08, cl=0.078, ucl=0.079, lcl=0.077, direction="above",
                       transition="raised", severity="alarm"),
    }
    TEMPLATES = {k: v.model_dump(mode="json") for k, v in TEMPLATES.items()}

    def status(self, gearbox: str, valid: bool) -> bytes:
        rng = self.rng
        doc = dict(self.TEMPLATES["status"], gearbox=gearbox,
                   role=["sim", "monitor", "record", "view", "replay"][int(rng.integers(5))],
                   state=["starting", "running", "learning", "monitoring", "stopped"][int(rng.integers(5))])
        return json.dumps(doc).encode() if valid and rng.random() < 0.5 else self._mutate_json(doc, must_fail=not valid)

    def output(self, gearbox: str, valid: bool) -> tuple[str, bytes]:
        """A forged feature, chart point or alarm (what the viewer and the alarm printer read)."""
        rng = self.rng
        # No forged alarm on the good gearbox: the test itself listens to its alarms.
        topic = ["feature", "chart/ewma", "alarm"][int(rng.integers(2 if gearbox == GOOD else 3))]
        doc = dict(self.TEMPLATES[topic], gearbox=gearbox, window_index=int(rng.integers(0, 10**6)))
        return topic, (json.dumps(doc).encode() if valid and rng.random() < 0.5 else
                       self._mutate_json(doc, must_fail=not valid))

    def next(self) -> tuple[str, bytes]:
        rng = self.rng
        # The good gearbox's keys, with what the monitor must reject only; from its first chunk on
        # (before it, a chunk of another rate or index would be its stream's start).
        good = self.good_end > 0 and rng.random() < 0.3
        gearbox = GOOD if good else self._gearbox()
        kind = int(rng.integers(10))
        if kind < 4:
            key, payload = "accel", self.bad_accel_for_good() if good else self.accel_for_other()
        elif kind < 6:
            key, payload = "tach", self.tach(gearbox, valid=not good)
        elif kind < 8:
            key, payload = "status", self.status(gearbox, valid=not good)
        else:
            key, payload = self.output(gearbox, valid=not good)
        if rng.random() < 0.02:  # deeper, shorter or foreign keys
            key = ["accel/extra", "accel/x/y/z", "", "node", "state"][int(rng.integers(5))]
        full = f"gearmon/{gearbox}/{key}".rstrip("/")
        if rng.random() < 0.01:
            full = ["gearmon", "gearmon/" + "deep/" * 40 + "accel", "other/accel", f"gearmon/{gearbox}"][int(rng.integers(4))]
        return full, payload


def alarm_essentials(alarms: list[dict]) -> list[tuple]:
    return [(a["chart"], a["feature"], a["window_index"], a["transition"], a["direction"], a["statistic"])
            for a in alarms]


def run(tmp_path, fuzz: bool) -> dict:
    """The good stream through live nodes, with or without the fuzz interleaved; what came out."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    good_alarms: list[dict] = []
    refused = sent = 0
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 20), router.stderr()
        nodes = [
            Node(["monitor", "--gearbox", "*", "--learn", str(LEARN), "--state-dir", str(tmp_path / "state"),
                  "--stale-after", "60", *connect], tmp_path),
            Node(["record", "--out", str(tmp_path / "fuzz.mcap"), "--state-timeout", "0.1", *connect], tmp_path),
            # The viewer watches the good gearbox (a third of the hostile messages are on its keys):
            # watching every gearbox, each new id makes it send its whole layout again, so that the
            # 150 hostile ids alone would cost it about a gigabyte of .rrd (docs/reliability.md).
            Node(["view", "--headless", "--save", str(tmp_path / "view.rrd"), "--gearbox", GOOD, *connect], tmp_path),
            Node(["alarms", *connect], tmp_path),
        ]
        for node in nodes:
            node.start()
        try:
            with zenoh.open(client_config(port)) as session:
                for role in ("monitor", "record", "view", "alarms"):  # each subscribed: its token
                    assert wait_for(lambda: any(True for _ in session.liveliness().get(f"gearmon/node/{role}/*", timeout=1.0))
                                    or not all(n.alive() for n in nodes), 90), {n.name: n.stderr()[-800:] for n in nodes}
                traffic = Traffic(session)
                session.declare_subscriber(f"gearmon/{GOOD}/alarm", lambda s: good_alarms.append(json.loads(s.payload.to_bytes())))
                block = dict(congestion_control=zenoh.CongestionControl.BLOCK)
                accel = session.declare_publisher(f"gearmon/{GOOD}/accel", **block)
                tach = session.declare_publisher(f"gearmon/{GOOD}/tach", **block)
                assert wait_for(lambda: accel.matching_status.matching, 30)
                fuzzer = Fuzzer(seed=11)
                chunks = list(good_stream())
                per_chunk = FUZZ_MESSAGES / len(chunks) if fuzz else 0
                rng = np.random.default_rng(5)
                for first, samples, pulses in chunks:
                    for _ in range(int(rng.poisson(per_chunk)) if fuzz else 0):
                        key, payload = fuzzer.next()
                        try:
                            session.put(key, payload, **block)
                            sent += 1
                        except zenoh.ZError:  # not a key expression at all: zenoh refuses it here
                            refused += 1
                    accel.put(accel_chunk.encode(first, FS, first / FS, samples))
                    tach.put(tach_payload(GOOD, first, samples.size, pulses))
                    fuzzer.good_end = first + samples.size
                while fuzz and sent < FUZZ_MESSAGES:  # the Poisson draw fell short: the rest at the end
                    key, payload = fuzzer.next()
                    try:
                        session.put(key, payload, **block)
                        sent += 1
                    except zenoh.ZError:
                        refused += 1
                total = chunks[-1][0] + chunks[-1][1].size
                # The monitor through the whole good stream, and the recorder and viewer through all of it.
                assert wait_for(lambda: (s := traffic.last("monitor", GOOD)) is not None and s.last_index == total - 1,
                                240), (traffic.last("monitor", GOOD), nodes[0].stderr()[-2000:])
                assert traffic.recorder_has_all(timeout=240), traffic.last("record")
                assert traffic.viewer_has_all(GOOD, timeout=240), traffic.last("view", GOOD)
                monitor_status = traffic.last("monitor", GOOD)
                assert wait_for(lambda: len(good_alarms) == monitor_status.counters["alarms"], 30)
                # The recorder's status of the good gearbox (one a second) once it has the last sample.
                assert wait_for(lambda: (r := traffic.last("record", GOOD)) is not None and r.last_index == total - 1,
                                60), traffic.last("record", GOOD)
                record_status = traffic.last("record", GOOD)
                dead = {n.name: n.stderr()[-2000:] for n in nodes if not n.alive()}
                assert not dead, dead
        finally:
            codes = {n.name: n.stop(30) for n in nodes}
    assert set(codes.values()) == {0}, (codes, {n.name: n.stderr()[-2000:] for n in nodes})
    for node in nodes:
        assert "Traceback" not in node.stderr(), (node.name, node.stderr()[-3000:])
    return {"alarms": good_alarms, "monitor": monitor_status, "record": record_status, "sent": sent,
            "refused": refused, "nodes": nodes}


@pytest.mark.slow
def test_live_nodes_survive_100_000_structured_hostile_messages_and_the_good_alarms_do_not_change(tmp_path):
    clean = run(tmp_path / "clean", fuzz=False)
    fuzzed = run(tmp_path / "fuzz", fuzz=True)
    assert fuzzed["sent"] >= FUZZ_MESSAGES
    assert any(a["transition"] == "raised" for a in clean["alarms"]), "the good stream must raise an alarm"
    assert alarm_essentials(fuzzed["alarms"]) == alarm_essentials(clean["alarms"])
    total = round(GOOD_SECONDS * FS)
    for run_ in (clean, fuzzed):  # the good stream whole at the monitor and the recorder
        assert run_["monitor"].counters["samples"] == total and run_["monitor"].counters["gaps"] == 0
        assert run_["record"].counters["samples"] == total and run_["record"].counters["gaps"] == 0
    rejected = fuzzed["monitor"].counters["rejected"]
    assert rejected > 0 and clean["monitor"].counters["rejected"] == 0
    print(f"fuzz: {fuzzed['sent']} hostile messages ({fuzzed['refused']} keys refused by zenoh itself) among "
          f"{total // CHUNK} good chunks; monitor, recorder, viewer, alarm printer alive and exit 0; "
          f"{len(fuzzed['alarms'])} good alarms equal to the clean run's; {rejected} rejected on the good gearbox")
