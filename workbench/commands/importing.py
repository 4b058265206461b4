"""``workbench import``: ROS bags or CSV files -> a demonstration set; and ``workbench demos --task
pick-place-3d``, which records the bundled 3D example as bags."""

from __future__ import annotations

import argparse
from pathlib import Path

DEMO_TASKS = ("dust", "pick-place-3d")
BAG_FORMATS = ("ros2-sqlite3", "ros2-mcap", "ros1")
"""``workbench.io.bag_writing.BAG_FORMATS``, spelled out so that building the parser does not load
rosbags."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``import``."""
    command = subparsers.add_parser(
        "import",
        help="read ROS 1 / ROS 2 bags of tracked frames, or CSV files, into a demonstration set",
        description="Read ROS 1 .bag files or ROS 2 bag folders (sqlite3 or mcap), one demonstration "
        "each: the tool's position in the world from /tf and /tf_static, and each task frame's pose, "
        "observed where its tracker reported it. Or read CSV files, one demonstration each, with "
        "columns t, the outputs, and <frame>_x, <frame>_y, <frame>_yaw (or <frame>_x/_y/_z/_qw/_qx/"
        "_qy/_qz) per frame, empty where the frame is not seen. Writes OUT.npz with its .json sidecar.",
    )
    command.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                         help="bags (or .csv files), one per demonstration")
    command.add_argument("--tool", metavar="FRAME", help="bags: the frame of the moving tool")
    command.add_argument("--frames", nargs="+", metavar="FRAME", help="bags: the task frames")
    command.add_argument("--world", default="world", metavar="FRAME", help="the fixed frame (default world)")
    command.add_argument("--rate", type=float, metavar="HZ", help="resample at HZ (default: the tool stamps)")
    command.add_argument(
        "--max-gap",
        type=float,
        metavar="S",
        help="a frame is observed within S seconds of a transform of it (default 2.5 median periods)",
    )
    command.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    command.add_argument("-o", "--out", type=Path, required=True, metavar="OUT.npz", help="the set to write")
    command.set_defaults(func=run_import)


def add_demo_arguments(demos: argparse.ArgumentParser) -> None:
    """``--task`` and ``--bag-format`` of ``workbench demos``."""
    demos.add_argument(
        "--task",
        choices=DEMO_TASKS,
        default="dust",
        help="dust (a dataset, the default) or pick-place-3d (ROS bags of a 3D pick and place, "
        "written into the folder --out)",
    )
    demos.add_argument(
        "--bag-format", choices=BAG_FORMATS, default="ros2-sqlite3", help="pick-place-3d: the bags' format"
    )


def run_import(args: argparse.Namespace) -> int:
    from workbench import io

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: the file name must end in .npz (a .json sidecar goes beside it)")
    existing = [p for p in (out, io.sidecar_path(out)) if p.exists()]
    if existing and not args.force:
        raise ValueError(f"{existing[0]} exists; pass --force to overwrite it")
    csvs = [p.suffix.lower() == ".csv" for p in args.bags]
    if any(csvs):
        if not all(csvs) or args.tool or args.frames or args.rate or args.max_gap:
            raise ValueError("CSV files are read as they are: give only .csv files, without --tool, "
                             "--frames, --rate or --max-gap")
        demoset = io.import_csv(args.bags)
        source = f"outputs {', '.join(demoset.output_names)}"
    else:
        if not args.tool or not args.frames:
            raise ValueError("bags need --tool FRAME and --frames F1 [F2 ...] (the tracked frames)")
        demoset = io.import_bags(args.bags, tool=args.tool, frames=args.frames, world=args.world,
                                 rate=args.rate, max_gap=args.max_gap)
        source = f"tool {args.tool!r} in {args.world!r}"
    path = io.save_dataset(out, demoset)
    steps = [demo.n_steps for demo in demoset.demos]
    print(
        f"wrote {path} and {io.sidecar_path(path).name}: {demoset.n_demos} demonstrations "
        f"({min(steps)}-{max(steps)} steps), {source}, frames {', '.join(demoset.frame_names)}"
    )
    for name in demoset.frame_names:
        spans = [w[name] for w in demoset.unobserved_windows() if name in w]
        if spans:
            seconds = sum(b - a for demo_spans in spans for a, b in demo_spans)
            print(f"  {name}: unobserved in {len(spans)} of {demoset.n_demos} demonstrations "
                  f"({seconds / len(spans):.2f} s each on average)")
    return 0


def run_pick_place_demos(args: argparse.Namespace) -> int:
    """``workbench demos --task pick-place-3d --out DIR``: record the 3D example as bags."""
    from workbench.tasks import pick_place

    for flag, given in (("--show", args.show is not None), ("--occlude", bool(args.occlude)),
                        ("--no-occlusions", args.no_occlusions)):
        if given:
            raise ValueError(f"{flag} is for the dust task; pick-place-3d writes bags (give --out DIR)")
    if args.out is None:
        raise ValueError("pick-place-3d writes one bag per demonstration: give --out DIR (a folder)")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    recordings = pick_place.generate(args.n, args.seed, noise=pick_place.DEFAULT_NOISE)
    paths = pick_place.write_recordings(args.out, recordings, args.bag_format)
    print(f"wrote {len(paths)} {args.bag_format} bags to {args.out}: {paths[0].name} .. {paths[-1].name}")
    print(f"  import them: workbench import {Path(args.out) / 'pick_place_*'} --tool {pick_place.TOOL} "
          f"--frames {' '.join(pick_place.FRAMES)} -o pick.npz")
    return 0
