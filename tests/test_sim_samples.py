"""The simulator publishes, to the bit, the samples of one long Gearbox run with the crack set at
the onset sample: generating 0.2 s per model call (ChunkFeed) instead of one call per chunk
changes no sample, no sensor time and no tach pulse. In process for several chunk sizes and
onsets, and through a real `gearmon sim` process on 127.0.0.1."""

from __future__ import annotations


import numpy as np
import pytest
import zenoh

from gearmodel.gearbox import Gearbox
from gearmodel.parameters import GearParameters
from schemas import accel_chunk, keys
from schemas.messages import Tach
from services.nodes.sim import ChunkFeed, model_block
from test_reliability_harness import Node, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

QUICK = GearParameters(transient_s=0.01)  # the start-up length does not matter here


def one_run(params, crack, onset_index, total, noise_var=0.001, seed=0, **realism):
    """The reference: one call up to the onset healthy, one call for the rest with the crack."""
    gb = Gearbox(params, crack=0.0, noise_var=noise_var, seed=seed, dof="y1", **realism)
    blocks = [gb.generate(min(onset_index, total))] if onset_index > 0 else []
    gb.crack = crack
    blocks.append(gb.generate(total - sum(len(b.signal) for b in blocks)))
    return (np.concatenate([b.signal for b in blocks]), np.concatenate([b.t for b in blocks]),
            np.concatenate([b.tach_indices for b in blocks]))


@pytest.mark.parametrize("chunk, onset_index, total", [
    (308, 10_000, 20_000),  # the onset inside a chunk inside a model block
    (308, 6160, 14_000),  # the onset on a model block boundary
    (500, 0, 7_777),  # cracked from the start; the last chunk short
    (7000, 3_333, 15_000),  # chunks larger than 0.2 s
])
@pytest.mark.parametrize("realism", [{}, "everything"])
def test_chunks_from_model_blocks_equal_one_long_run_to_the_bit(chunk, onset_index, total, realism):
    if realism == "everything":  # every realism option of `gearmon sim`, as the node builds them
        from services.settings import Realism

        realism = Realism(crack_profile="smooth", antialias=9000.0, speed_fluctuation=0.5, fluctuation_hz=3.0,
                          tach_offset=2.5, tach_jitter=1.0, noise_colour="band").gearbox_options()
    signal, t, pulses = one_run(QUICK, 0.1, onset_index, total, **realism)
    gb = Gearbox(QUICK, crack=0.0, noise_var=0.001, seed=0, dof="y1", **realism)
    feed = ChunkFeed(gb, model_block(chunk, gb.fs), onset_index, 0.1, total)
    got_signal, got_pulses, produced = [], [], 0
    while produced < total:
        n = min(chunk, total - produced)
        first, first_t, s, p = feed.take(n)
        assert first == produced and first_t == t[produced]
        got_signal.append(s)
        got_pulses.append(p)
        produced += n
    assert np.array_equal(np.concatenate(got_signal), signal)
    assert np.array_equal(np.concatenate(got_pulses), pulses)
    assert gb.next_index == total  # nothing generated past the end


def test_the_sim_process_publishes_the_samples_of_one_long_run(tmp_path):
    port = free_port()
    chunks: list[tuple[int, float, np.ndarray]] = []
    tachs: list[Tach] = []
    crack, onset, seed, duration = 0.1, 0.3, 5, 1.0
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10), router.stderr()
        with zenoh.open(client_config(port)) as session:
            def on_accel(sample):
                c = accel_chunk.decode(sample.payload.to_bytes())
                chunks.append((c.first_index, c.sensor_time_s, c.samples))

            session.declare_subscriber(keys.accel("g1"), on_accel)
            session.declare_subscriber(keys.tach("g1"), lambda s: tachs.append(Tach.model_validate_json(s.payload.to_bytes())))
            sim = Node(["sim", "--gearbox", "g1", "--crack", str(crack), "--onset", str(onset), "--seed", str(seed),
                        "--speed", "max", "--duration", str(duration), "--connect", f"tcp/127.0.0.1:{port}"],
                       tmp_path).start()
            assert sim.wait(120) == 0, sim.stderr()
            total = round(duration * 30800)
            assert wait_for(lambda: sum(len(c[2]) for c in chunks) >= total, 10)
            assert wait_for(lambda: tachs and tachs[-1].block_end_index >= total, 10)  # the last tach message too
    params = GearParameters()
    signal, t, pulses = one_run(params, crack, round(onset * params.fs), total, seed=seed)
    chunks.sort(key=lambda c: c[0])
    assert [c[0] for c in chunks] == list(range(0, total, 308))
    assert np.array_equal(np.concatenate([c[2] for c in chunks]), signal.astype("<f4"))
    assert [c[1] for c in chunks] == [float(t[c[0]]) for c in chunks]
    assert sorted(i for m in tachs for i in m.pulse_indices) == pulses.tolist()


def test_the_source_record_names_the_realism_options_that_differ_from_the_papers():
    from services.settings import SimConfig
    from services.nodes.sim import source

    gb = Gearbox(QUICK)
    assert source(SimConfig(gearbox="g1"), "sim-1", gb).realism == {}
    config = SimConfig(gearbox="g1", crack_profile="smooth", tach_offset=2.0, noise_colour="pink")
    assert source(config, "sim-1", gb).realism == {"crack_profile": "smooth", "tach_offset": 2.0, "noise_colour": "pink"}
