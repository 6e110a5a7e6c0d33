"""``blurmeter gui``: the operator's desktop app (``docs/user-guide.md``)."""

from __future__ import annotations

from pathlib import Path

from . import CliError

HELP = "open the operator's window (rig, camera, pipeline, session, calibration, log)"


def register(sub) -> None:
    p = sub.add_parser("gui", help=HELP, description=HELP + ". See docs/user-guide.md.")
    p.add_argument("--rig", metavar="PORT",
                   help="connect at start: a serial port (/dev/ttyACM0, COM3), sim://[?options] or simavr://")
    p.add_argument("--camera", metavar="SPEC",
                   help="camera to open: sim, folder:PATH, opencv:N (opened once the rig is connected)")
    p.add_argument("--session", metavar="PLAN",
                   help="load a plan (TOML); with --rig it runs as soon as rig and camera are ready")
    p.add_argument("--model", metavar="FILE", help="load a calibration model for live velocity estimates")
    p.add_argument("--open", metavar="PATH", dest="open_path",
                   help="open a finished session folder or an image file")
    p.add_argument("--screenshot", metavar="PNG",
                   help="save a picture of the window after --after seconds, then exit 0")
    p.add_argument("--after", metavar="SECONDS", type=float, default=None,
                   help="seconds the app runs before --screenshot is taken (default 5); with "
                        "--after-captures the longest wait for them (default 120)")
    p.add_argument("--after-captures", metavar="N", type=int, default=None,
                   help="with --screenshot and a running --session: take the picture as soon as the "
                        "session has stored N images (exit 2 if it ends first or --after passes)")
    p.add_argument("--panel", choices=("camera", "rig", "session", "pipeline", "calibration", "log"),
                   help="bring this panel to the front; with --screenshot, picture only it")
    p.add_argument("--settings", metavar="INI",
                   help="keep layout and last choices in this INI file instead of the user's settings")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.after is not None and args.after < 0:
        raise CliError(f"--after must be >= 0 seconds, got {args.after}")
    if args.after_captures is not None:
        if args.after_captures < 1:
            raise CliError(f"--after-captures must be >= 1 image, got {args.after_captures}")
        if not (args.screenshot and args.session and args.rig):
            raise CliError("--after-captures needs --screenshot, --session and --rig (it waits for the "
                           "session's captures)")
    after = args.after if args.after is not None else 120.0 if args.after_captures else 5.0
    for opt, value in (("--session", args.session), ("--model", args.model), ("--open", args.open_path)):
        if value and not Path(value).exists():
            raise CliError(f"{opt} {value}: no such file or folder")
    if args.screenshot:
        parent = Path(args.screenshot).resolve().parent
        if not parent.is_dir():
            raise CliError(f"--screenshot {args.screenshot}: folder {parent} does not exist")
    try:
        from ..gui.app import run as run_app
    except ImportError as exc:
        raise CliError(f"the GUI needs PySide6-Essentials and pyqtgraph (pip install 'blurmeter[gui]'): "
                       f"{exc}") from None
    return run_app(rig=args.rig, camera=args.camera, session=args.session, screenshot=args.screenshot,
                   after=after, after_captures=args.after_captures, panel=args.panel, model=args.model,
                   open_path=args.open_path, settings=args.settings)
