"""``handbridge calib``: stereo calibration from chessboard pairs, and rig inspection."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from handbridge.commands.groups import command_group
from handbridge.commands.options import CommandHelp, add_command, json_option
from handbridge.commands.output import print_result
from handbridge.errors import CalibrationError

if TYPE_CHECKING:
    from handbridge.stereo.calibration import StereoCalibration

CALIBRATE_EXAMPLE = """example:
  handbridge calib calibrate --pairs ../shared/data/stereo_chessboard --board 9x6 \\
      --square 0.025 --out calib/my_rig.yaml
  handbridge calib calibrate --left-glob 'shots/L_*.png' --right-glob 'shots/R_*.png' \\
      --board 9x6 --square 0.03 --out rig.yaml --json"""

SHOW_EXAMPLE = """example:
  handbridge calib show handbridge/data/calib/default.yaml
  handbridge calib show handbridge/data/calib/thesis_800x600.yaml --json
  handbridge calib show left.yaml --ros-right right.yaml   (a ROS camera_info pair)"""


CALIBRATE_HELP = CommandHelp(
    help="calibrate a stereo rig from chessboard image pairs",
    description=(
        "Find the chessboard in every image (sub-pixel corners), calibrate each camera, "
        "then R and T with the intrinsics fixed; print the RMS reprojection errors [px] "
        "and write the rig as OpenCV FileStorage YAML (K1 D1 K2 D2 R T, image size)."
    ),
    epilog=CALIBRATE_EXAMPLE,
)
"""What `handbridge calib calibrate --help` says."""

SHOW_HELP = CommandHelp(
    help="print a rig file (intrinsics, R, T, baseline, field of view)",
    description="Load a rig file (OpenCV FileStorage, or a ROS camera_info pair) and print it.",
    epilog=SHOW_EXAMPLE,
)
"""What `handbridge calib show --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``calib calibrate`` and ``calib show`` to the handbridge parser."""
    _, inner = command_group(
        sub,
        "calib",
        dest="calib_command",
        metavar="CALIB_COMMAND",
        help="stereo rig calibration and inspection",
        description="Stereo rig files: calibrate from chessboard pairs, show a rig.",
        epilog="example: handbridge calib show handbridge/data/calib/default.yaml",
    )

    cal = add_command(inner, "calibrate", _calibrate, CALIBRATE_HELP)
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--pairs", metavar="DIR", help="folder with left<S>/right<S> images (left01.jpg ...)"
    )
    src.add_argument("--left-glob", metavar="GLOB", help="left images (sorted, paired in order)")
    cal.add_argument("--right-glob", metavar="GLOB", help="right images (with --left-glob)")
    cal.add_argument(
        "--board", default="9x6", help="inner corners COLSxROWS (default: %(default)s)"
    )
    cal.add_argument(
        "--square", type=float, default=0.025, help="square size [m] (default: %(default)s)"
    )
    cal.add_argument("--out", required=True, metavar="FILE", help="rig file to write (.yaml)")
    json_option(cal, "print a JSON summary instead")

    show = add_command(inner, "show", _show, SHOW_HELP)
    show.add_argument("file", metavar="FILE", help="rig file (or the left ROS camera_info)")
    show.add_argument(
        "--ros-right", metavar="FILE", help="right ROS camera_info: read FILE as a ROS pair"
    )
    json_option(show, "print JSON")


def _calibrate(args: argparse.Namespace) -> int:
    from handbridge.stereo.calibration import Chessboard, calibrate_stereo, pair_files

    if args.left_glob is not None and args.right_glob is None:
        raise CalibrationError("--left-glob needs --right-glob")
    if args.pairs is not None and args.right_glob is not None:
        raise CalibrationError("--right-glob goes with --left-glob, not with --pairs")
    from handbridge.outputs import atomic_output, check_output
    from handbridge.stereo.rigfile import FILESTORAGE_SUFFIXES

    out = check_output(args.out, "--out", suffixes=FILESTORAGE_SUFFIXES)
    board = Chessboard.parse(args.board, args.square)
    pairs = pair_files(args.pairs, args.left_glob, args.right_glob)
    result = calibrate_stereo(pairs, board)
    with atomic_output(out) as tmp:
        result.rig.save(tmp)
    summary = result.summary()
    summary["out"] = str(out)
    summary["rig"] = result.rig.summary()
    print_result(args, summary, lambda: _print_calibration(result, len(pairs), out))
    return 0


def _print_calibration(result: StereoCalibration, pairs: int, out: Path) -> None:
    print(f"pairs: {pairs} given, {len(result.used)} used, {len(result.rejected)} rejected")
    for name, reason in result.rejected:
        print(f"  rejected {name}: {reason}")
    print(f"{'':14s}{'RMS [px]':>10s}{'views':>8s}")
    print(f"{'left camera':14s}{result.rms_left:10.4f}{result.views_left:8d}")
    print(f"{'right camera':14s}{result.rms_right:10.4f}{result.views_right:8d}")
    print(f"{'stereo':14s}{result.rms_stereo:10.4f}{len(result.used):8d}")
    worst = int(result.per_view_rms.max(axis=1).argmax())
    print(
        f"worst pair: {result.used[worst]} "
        f"({result.per_view_rms[worst, 0]:.3f} / {result.per_view_rms[worst, 1]:.3f} px)"
    )
    _print_rig(result.rig.summary())
    print(f"wrote {out}")


def _show(args: argparse.Namespace) -> int:
    from handbridge.stereo.rig import StereoRig

    path = Path(args.file)
    rig = StereoRig.from_ros(path, args.ros_right) if args.ros_right else StereoRig.load(path)
    summary = rig.summary()
    summary["file"] = str(path)

    def text() -> None:
        print(f"rig {path}")
        _print_rig(summary)

    print_result(args, summary, text)
    return 0


def _print_rig(s: dict[str, Any]) -> None:
    print(
        f"{'camera':8s}{'size':>10s}{'fx':>10s}{'fy':>10s}{'cx':>9s}{'cy':>9s}"
        f"{'fov h/v [deg]':>15s}  distortion"
    )
    for side in ("left", "right"):
        c = s[side]
        dist = " ".join(f"{d:+.4g}" for d in c["dist"]) or "none"
        print(
            f"{side:8s}{c['width']:>5d}x{c['height']:<4d}{c['fx']:10.2f}{c['fy']:10.2f}"
            f"{c['cx']:9.2f}{c['cy']:9.2f}{c['fov_deg'][0]:8.1f}/{c['fov_deg'][1]:<6.1f}  {dist}"
        )
    t = s["T"]
    ctr = s["right_center_m"]
    print(f"T [m]          ({t[0]:+.5f}, {t[1]:+.5f}, {t[2]:+.5f})  (X_right = R X_left + T)")
    print(f"right centre   ({ctr[0]:+.5f}, {ctr[1]:+.5f}, {ctr[2]:+.5f}) m in the left frame")
    print(f"baseline       {s['baseline_m']:.5f} m")
    print(f"rotation       {s['rotation_deg']:.4f} deg")
