"""Time ``Codec.decode`` over a mix of every WSP frame, for replaying recordings.

Usage: .venv/bin/python bench/bench_codec.py [repeats] [copies]

The frames are the golden vectors (``can_dbc.golden.vectors``: every message of the
DBC at raw minimum, raw maximum and a typical value), each repeated ``copies`` times
and interleaved, so E2E-protected and plain frames of all lengths are mixed.  Each
repeat decodes the whole list (physical values, CRC checked) between two
perf_counter_ns readings.  Prints the median, best and worst decode rate in frames/s
over the repeats; the replay target is 100 000 frames/s.  No assertion: this is a
measurement, not a test.
"""

from __future__ import annotations

import gc
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from can_dbc import Codec  # noqa: E402
from can_dbc.golden import vectors  # noqa: E402

TARGET_FRAMES_PER_S = 100_000.0


def main(repeats: int = 15, copies: int = 200) -> int:
    codec = Codec()
    golden = [(codec.frame_id(name), data) for name, _raw, data in vectors(codec)]
    frames = golden * copies
    decode = codec.decode
    for frame_id, data in golden:  # warm up, and prove every frame decodes
        decode(frame_id, data)
    rates: list[float] = []
    gc.disable()
    try:
        for _ in range(repeats):
            start = time.perf_counter_ns()
            for frame_id, data in frames:
                decode(frame_id, data)
            elapsed_ns = time.perf_counter_ns() - start
            rates.append(len(frames) * 1e9 / elapsed_ns)
    finally:
        gc.enable()
    median = statistics.median(rates)
    print(
        f"decode: {len(frames)} frames ({len(golden)} distinct) x {repeats} repeats: "
        f"median {median:,.0f} frames/s ({1e6 / median:.2f} us/frame), "
        f"best {max(rates):,.0f}, worst {min(rates):,.0f}; "
        f"target {TARGET_FRAMES_PER_S:,.0f} frames/s"
    )
    return 0


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    raise SystemExit(main(*args))
