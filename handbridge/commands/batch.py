"""``handbridge batch``: one operation over many items, as independent tasks on Ray."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from handbridge.commands.output import print_result


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``batch`` to the handbridge parser."""
    b = sub.add_parser(
        "batch",
        help="track / retarget / export / replay many items as independent tasks on Ray",
        description=(
            "Runs one operation on every item as an independent task: on a local Ray "
            "instance (nothing to start; --workers CPUs), on an existing Ray cluster "
            "(--address HOST:PORT), or in this process when Ray is not installed (it says "
            "so). An item whose output already exists is skipped, so a rerun after a crash "
            "finishes only the rest; outputs are written under a temporary name and renamed "
            "when complete. A failing item is reported with its error and the others go on.\n"
            "outputs (OUT/<stem>...): track .poses.npz, retarget .q.npz, export .lerobot/, "
            "replay .replay.json"
        ),
        epilog=(
            "examples:\n"
            "  handbridge batch replay captures/*.mcap --out replays --workers 2\n"
            "  handbridge batch export captures/*.mcap --out datasets --address 127.0.0.1:6379\n"
            "  handbridge batch retarget poses/*.poses.npz --out q --robot shadow"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    b.add_argument("op", choices=("track", "retarget", "export", "replay"))
    b.add_argument("items", type=Path, nargs="+", help="inputs (captures, pose files)")
    b.add_argument("--out", type=Path, required=True, help="output folder")
    b.add_argument("--address", default=None, help="Ray cluster HOST:PORT (default: local)")
    b.add_argument("--workers", type=int, default=2, help="parallel tasks (default 2)")
    b.add_argument("--in-process", action="store_true", help="no Ray: one item after another")
    b.add_argument("--robot", default="allegro", help="retarget: robot")
    b.add_argument("--side", choices=("right", "left"), default="right", help="retarget: side")
    b.add_argument("--json", action="store_true", help="print the results as JSON")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_batch)


def _batch(args: argparse.Namespace) -> int:
    from handbridge.batch import BatchConfig, TaskOptions, plan, run_batch
    from handbridge.batch.runner import progress_printer
    from handbridge.glbackend import select_gl_backend
    from handbridge.pipeline import use_checkout_models

    select_gl_backend()  # chosen here, forwarded to the workers
    use_checkout_models()
    plan(args.op, args.items, args.out)  # bad input is refused before anything starts
    config = BatchConfig(
        workers=args.workers,
        address=args.address,
        engine="in-process" if args.in_process else None,
        options=TaskOptions(robot=args.robot, side=args.side),
    )
    report = run_batch(
        args.op,
        [str(i) for i in args.items],
        args.out,
        config,
        progress_printer(len(args.items), quiet=args.quiet or args.json),
    )
    record = {
        "op": report.op,
        "engine": report.engine,
        "items": len(report.results),
        "done": report.count("done"),
        "skipped": report.count("skipped"),
        "failed": report.count("failed"),
        "frames": report.frames,
        "wall_s": report.wall,
        "startup_s": report.startup,
        "warm_up_s": report.warm_up,
        "frames_per_s": report.fps,
        "results": [r.to_record() for r in report.results],
    }

    def text() -> None:
        if report.engine.startswith("in-process (Ray"):
            print("note: Ray is not installed; ran the items in this process, one after another")
        print(report.table())

    print_result(args, record, text)
    return 1 if report.count("failed") else 0
