"""The simulator's work per published chunk, without Zenoh: one model call per chunk (as it was)
against 0.2 s model blocks sliced into chunks (services.nodes.sim.ChunkFeed), side by side.

    .venv/bin/python bench/sim.py                  # 5 rounds of 20 s of signal each way
    .venv/bin/python bench/sim.py --rounds 9 --seconds 10

Each round times both ways on the same machine state (the order alternates) and includes what the
loop does besides the model: the chunk encoding and the tach message. Reports the medians, their
spread, the ratio, and what they mean in multiples of real time on one core.
"""

from __future__ import annotations

import argparse
import statistics
import time

from gearmodel.gearbox import Gearbox
from gearmodel.parameters import GearParameters
from schemas import accel_chunk
from schemas.geometry import PAPER_SAMPLE_RATE
from schemas.messages import Tach
from services.nodes.sim import ChunkFeed, model_block

CHUNK = 308


def per_chunk(gearbox: Gearbox, n_chunks: int) -> None:
    for _ in range(n_chunks):
        block = gearbox.generate(CHUNK)
        _publishable(block.start_index, float(block.t[0]), block.signal, block.tach_indices)


def from_blocks(gearbox: Gearbox, n_chunks: int) -> None:
    feed = ChunkFeed(gearbox, model_block(CHUNK, gearbox.fs), onset_index=0, crack=gearbox.crack)
    for _ in range(n_chunks):
        _publishable(*feed.take(CHUNK))


def _publishable(first, first_t, signal, pulses) -> None:
    accel_chunk.encode(int(first), PAPER_SAMPLE_RATE, first_t, signal)
    Tach(gearbox="g", sample_rate=PAPER_SAMPLE_RATE, block_start_index=int(first), block_end_index=int(first) + len(signal),
         pulse_indices=[int(i) for i in pulses]).model_dump_json().encode()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0, help="sensor seconds per way per round")
    args = parser.parse_args(argv)
    params = GearParameters()
    n_chunks = round(args.seconds * params.fs / CHUNK)
    ways = {"one model call per chunk": per_chunk, "0.2 s model blocks": from_blocks}
    times: dict[str, list[float]] = {name: [] for name in ways}
    for r in range(args.rounds):
        order = list(ways.items()) if r % 2 == 0 else list(ways.items())[::-1]
        for name, run in order:
            gearbox = Gearbox(params, crack=0.0, noise_var=0.001, seed=r, dof="y1")
            run(gearbox, 10)  # compiled and warm
            start = time.perf_counter()
            run(gearbox, n_chunks)
            times[name].append(time.perf_counter() - start)
    base = statistics.median(times["one model call per chunk"])
    print(f"{n_chunks} chunks of {CHUNK} samples ({args.seconds:g} s of signal) per way, {args.rounds} rounds")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:<26} median {med * 1e6 / n_chunks:6.1f} us/chunk ({min(ts) * 1e6 / n_chunks:.1f}..{max(ts) * 1e6 / n_chunks:.1f}), "
              f"{args.seconds / med:5.1f}x real time on one core, ratio to per-chunk {med / base:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
