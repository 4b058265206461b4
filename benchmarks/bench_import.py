"""Import time of a 60 s recording (tool at 100 Hz, two tracked objects at 30 Hz) with ``import_bags``.

The recording is the pick-and-place demonstrator stretched to 60 s (6000 tool transforms, 1800
camera messages with the cup dropping out, two static links), written once per format. For each
format it prints the best and median wall time of ``--repeat`` imports, split into reading and
deserialising the messages (``read_transforms``) and resolving the tree at every step (the rest).
Not a test: run it by hand, ``python benchmarks/bench_import.py [--repeat 5] [--rate 50]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from workbench.io import import_bags
from workbench.io.bag_writing import BAG_FORMATS
from workbench.io.bags import read_transforms
from workbench.tasks import pick_place


def timings(fn, repeat: int) -> list[float]:
    result = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        result.append(time.perf_counter() - start)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of recording")
    parser.add_argument("--rate", type=float, default=None, help="resample at this rate (Hz)")
    args = parser.parse_args()

    recording = pick_place.generate(1, seed=0, duration=args.duration, noise=pick_place.DEFAULT_NOISE)[0]
    n_tool = len(recording.tool_times)
    n_camera = len(recording.camera_times)
    print(f"recording: {args.duration:g} s, {n_tool} tool transforms (100 Hz), {n_camera} camera messages "
          f"(30 Hz; cup and box, the cup lost for {recording.dropout[1] - recording.dropout[0]:.1f} s)"
          + (f", resampled at {args.rate:g} Hz" if args.rate else ""))
    with tempfile.TemporaryDirectory() as folder:
        for fmt in BAG_FORMATS:
            path = pick_place.write_recordings(Path(folder) / fmt, [recording], fmt)[0]

            def run(path=path):
                import_bags([path], tool="tool", frames=pick_place.FRAMES, rate=args.rate)

            total = timings(run, args.repeat)
            reading = timings(lambda path=path: read_transforms(path), args.repeat)
            print(f"  {fmt:12s}: import best {min(total):.3f} s, median {statistics.median(total):.3f} s "
                  f"(reading {min(reading):.3f} s, resolving {min(total) - min(reading):.3f} s)")


if __name__ == "__main__":
    main()
