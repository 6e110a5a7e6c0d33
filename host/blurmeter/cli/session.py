"""``blurmeter session {run,resume,list,show,export}``: calibration sessions on a rig."""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

from . import CliError
from ._common import velocity_line
from ._output import to_json
from ._progress import Progress

DESCRIPTION = """\
Run a calibration sweep on the rig: for each speed level of the plan, spin up,
wait until the board reports a stable speed, tune the trigger delay (delay_ms =
"auto"), capture per_level images, analyse each one, and at the end fit the MAQ
-> velocity calibration. A session is a folder (default runs/<name>-<UTC>/):
plan.toml, session.sqlite, images/<v>/<n>.jpg and images/manifest.csv, so
'blurmeter batch' reads it as a dataset. See docs/sessions.md.

  run PLAN --rig URL --camera SPEC   start a session (sim:// + sim for a simulated one)
  resume DIR                         continue after the last committed capture
  list [ROOT]                        sessions under ROOT (default ./runs)
  show DIR [--json]                  state, levels, calibration
  export DIR [--out D]               results.csv, summary.json, model.json
"""



def register(subparsers) -> None:
    p = subparsers.add_parser("session", help="run, resume and inspect calibration sessions",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="session_command", metavar="ACTION")
    sub.required = True

    run = sub.add_parser("run", help="start a session from a plan file")
    run.add_argument("plan", type=Path, metavar="PLAN", help="plan file (TOML)")
    _add_connection(run, required=True)
    run.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="session folder (default: ROOT/<name>-<UTC time>)")
    run.add_argument("--root", type=Path, default=Path("runs"), help="where new sessions go (default ./runs)")
    _add_output(run)
    run.set_defaults(func=_run)

    res = sub.add_parser("resume", help="continue an interrupted or failed session")
    res.add_argument("folder", type=Path, metavar="DIR")
    _add_connection(res, required=False)
    _add_output(res)
    res.set_defaults(func=_resume)

    ls = sub.add_parser("list", help="list sessions")
    ls.add_argument("root", type=Path, nargs="?", default=Path("runs"), metavar="ROOT")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=_list)

    show = sub.add_parser("show", help="state, levels and calibration of a session")
    show.add_argument("folder", type=Path, metavar="DIR")
    show.add_argument("--json", action="store_true")
    show.set_defaults(func=_show)

    exp = sub.add_parser("export", help="write results.csv, summary.json and model.json")
    exp.add_argument("folder", type=Path, metavar="DIR")
    exp.add_argument("--out", type=Path, default=None, metavar="D", help="default: DIR/export")
    exp.add_argument("--allow-incomplete", action="store_true",
                     help="export a session that is not finished or misses images (the model and "
                          "summary then say so and name the missing levels)")
    exp.add_argument("--velocity", choices=("reference", "nominal"), default=None,
                     help="fit on the speed the rig measured at each shot (reference) or on the level "
                          "(nominal, the paper's); default: the plan's velocity key (reference)")
    exp.add_argument("--json", action="store_true")
    exp.set_defaults(func=_export)


def _add_connection(p, *, required: bool) -> None:
    note = "" if required else " (default: the one recorded in the session)"
    p.add_argument("--rig", required=required, metavar="URL",
                   help="rig port: /dev/ttyACM0, COM3, sim://?speedup=max, simavr://" + note)
    p.add_argument("--camera", required=required, metavar="SPEC",
                   help="camera: sim, folder:PATH, opencv:0" + note)


def _add_output(p) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or log lines")


# ---- run / resume -------------------------------------------------------------------------------

def _open_devices(rig_url: str, camera_spec: str, plan):
    from ..camera import CameraError, open_camera
    from ..rig import RigError, open_rig

    try:
        rig = open_rig(rig_url)
    except RigError as exc:
        raise CliError(f"cannot connect to the rig: {exc}") from None
    except ValueError as exc:
        raise CliError(f"bad rig port {rig_url!r}: {exc}") from None
    try:
        camera = open_camera(camera_spec, rig=rig, settings=plan.camera)
    except CameraError as exc:
        rig.close()
        raise CliError(f"cannot open the camera: {exc}") from None
    return rig, camera


def _run(args) -> int:
    from ..session import PlanError, Session, SessionError, load_plan

    try:
        plan = load_plan(args.plan)
    except PlanError as exc:
        raise CliError(str(exc)) from None
    rig, camera = _open_devices(args.rig, args.camera, plan)
    try:
        try:
            session = Session.create(plan, rig, camera, out=args.out, root=args.root, rig_url=args.rig,
                                     camera_spec=args.camera)
        except SessionError as exc:
            raise CliError(str(exc)) from None
        return _drive(session, args)
    finally:
        camera.close()
        rig.close()


def _resume(args) -> int:
    from ..session import PlanError, Session, SessionError, load_plan, open_session

    try:
        with open_session(args.folder) as view:
            info = view.info
        plan = load_plan(args.folder / "plan.toml")
    except (SessionError, PlanError) as exc:
        raise CliError(str(exc)) from None
    rig_url = args.rig or info["rig_url"]
    camera_spec = args.camera or info["camera_spec"]
    if not rig_url or not camera_spec:
        raise CliError("the session records no rig or camera; give --rig and --camera")
    rig, camera = _open_devices(rig_url, camera_spec, plan)
    try:
        try:
            session = Session.resume(args.folder, rig, camera, rig_url=rig_url, camera_spec=camera_spec)
        except (SessionError, PlanError) as exc:
            raise CliError(str(exc)) from None
        return _drive(session, args)
    finally:
        camera.close()
        rig.close()


def _drive(session, args) -> int:
    """Run the session in a worker thread (Ctrl-C stops it cleanly) with a progress bar."""
    from ..session import SessionError

    quiet = args.quiet
    result: dict = {}
    bar_state = {"done": None, "failed_level": False}
    start = time.monotonic()
    if not quiet:
        print(f"session {session.folder}", file=sys.stderr)

    with Progress(1, "session", enabled=not quiet) as bar:
        def on_event(event):
            kind, data = event.kind, event.data
            if kind == "progress":
                if bar_state["done"] is None:
                    bar_state["done"] = data["done"]
                    bar.total = max(data["total"] - data["done"], 0)
                    return
                delta = data["done"] - bar_state["done"]
                bar_state["done"] = data["done"]
                if delta > 0:
                    # A failed level's missing images count as done, and as failed.
                    bar.advance(delta, failed=bar_state["failed_level"])
                bar_state["failed_level"] = False
            elif kind == "level_failed":
                bar_state["failed_level"] = True  # the runner's error log line says why
            elif kind == "log" and not quiet and data[0] in ("warning", "error"):
                # "warning" even for a failed level: "blurmeter: error:" means the command failed.
                print(f"\nblurmeter: warning: {data[1]}", file=sys.stderr)
            elif kind == "paused" and not quiet:
                print(f"\nblurmeter: paused: {data}", file=sys.stderr)
            elif kind == "resumed" and not quiet:
                print(f"blurmeter: resumed: {data}", file=sys.stderr)

        def work():
            try:
                result["summary"] = session.run(on_event)
            except SessionError as exc:
                result["error"] = exc
            except BaseException as exc:  # noqa: BLE001 - reported in the main thread
                result["crash"] = exc

        worker = threading.Thread(target=work, name="session")
        worker.start()
        try:
            while worker.is_alive():
                worker.join(0.2)
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP (cli.Terminated)
            session.abort()
            worker.join()
            print("\nblurmeter: stopped; continue with 'blurmeter session resume "
                  f"{session.folder}'", file=sys.stderr)
            return 128 + getattr(exc, "signum", 2)
    if "crash" in result:
        raise result["crash"]
    if "error" in result:
        raise CliError(f"{result['error']} [session folder: {session.folder}]")
    elapsed = time.monotonic() - start
    from ..session import open_session

    with open_session(session.folder) as view:
        doc = view.to_dict()
    doc["elapsed_s"] = round(elapsed, 3)
    if args.json:
        doc["summary"] = result.get("summary")
        print(to_json(doc, kind="session"))
    else:
        _print_session(doc, result.get("summary"), elapsed)
    failed = [lv for lv in doc["levels"] if lv["failed"]]
    return 0 if doc["state"] == "finished" and not failed else 1


# ---- list / show / export ------------------------------------------------------------------------

def _list(args) -> int:
    from ..session import SessionError, list_sessions, open_session

    rows = []
    for folder in list_sessions(args.root):
        try:
            with open_session(folder) as view:
                d = view.to_dict()
            rows.append({"folder": str(folder), "name": d["name"], "state": d["state"],
                         "created_utc": d["created_utc"], "captures": d["captures"], "planned": d["planned"]})
        except SessionError as exc:
            rows.append({"folder": str(folder), "error": str(exc),
                         "half_made": getattr(exc, "kind", "") == "half-made"})
    if args.json:
        print(to_json({"root": str(args.root), "sessions": rows}, kind="session-list"))
        return 0
    if not rows:
        print(f"no sessions under {args.root}")
        return 0
    print(f"{'state':<12} {'images':>9}  {'created (UTC)':<24} folder")
    for r in rows:
        if "error" in r:
            label = "half-made" if r.get("half_made") else "unreadable"
            print(f"{label:<12} {'':>9}  {'':<24} {r['folder']}: {r['error']}")
        else:
            print(f"{r['state']:<12} {r['captures']:>4}/{r['planned']:<4}  {r['created_utc'][:23]:<24} {r['folder']}")
    return 0


def _show(args) -> int:
    from ..session import SessionError, open_session

    try:
        with open_session(args.folder) as view:
            doc = view.to_dict()
            summary = view.calibration()
    except SessionError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(to_json(doc, kind="session"))
    else:
        _print_session(doc, summary, None)
    return 0


def _export(args) -> int:
    from ..session import SessionError, open_session
    from ..session.results import (contact_sheet, fit_model, reference_context, summarize_captures,
                                   write_export)

    out = args.out if args.out is not None else args.folder / "export"
    try:
        with open_session(args.folder) as view:
            incomplete = _incomplete(view)
            if incomplete is not None and not args.allow_incomplete:
                raise CliError(f"session {args.folder} is incomplete ({_describe_incomplete(incomplete)}): "
                               "its model would miss levels; resume it, or export with "
                               "--allow-incomplete (the model and summary are then marked incomplete)")
            captures = view.store.captures()
            plan = view.plan
            options = plan.pipeline_options()
            estimator = plan.estimator_record(options)
            ref = reference_context(view.store)
            fit = {"degree": plan.degree, "max_velocity": plan.max_velocity, "estimator": estimator,
                   "velocity": args.velocity or plan.velocity, **ref}
            summary = summarize_captures(view.folder, captures, options, **fit)
            model, error = fit_model(view.folder, captures, options, **fit)
            if incomplete is not None:
                summary["incomplete"] = incomplete
                if model is not None:
                    model.training["incomplete"] = incomplete
            written = write_export(out, view.folder, captures, summary, model, **ref)
            sheet = contact_sheet(view.folder, captures, view.store.levels(), options)
            if sheet is not None:
                from ..sim import encode_jpeg
                from ..session.store import write_durably

                write_durably(out / "levels.jpg", encode_jpeg(sheet, 90))
                written.append(out / "levels.jpg")
    except SessionError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write to {out}: {exc.strerror or exc}") from None
    if args.json:
        print(to_json({"folder": str(args.folder), "out": str(out), "files": [str(p) for p in written],
                       "images": len(captures), "model_error": error, "estimator": estimator,
                       "velocity_source": summary["velocity_source"], "incomplete": incomplete},
                      kind="session-export"))
    else:
        if incomplete is not None:
            print(f"blurmeter: warning: exported an incomplete session ({_describe_incomplete(incomplete)}); "
                  "model.json and summary.json say so", file=sys.stderr)
        for p in written:
            print(p)
        print(_velocity_line(summary, None if model is None else model.metrics.get("reference_u_mps")))
        if model is None:
            print(f"blurmeter: warning: no calibration model: {error}", file=sys.stderr)
        elif error:
            print(f"blurmeter: warning: {error}", file=sys.stderr)
    return 0


def _incomplete(view) -> dict | None:
    """``{state, missing_levels: [{velocity, captured, planned, status}]}`` when the session is not
    finished or a level has fewer images than planned; None when it is whole."""
    state = view.state
    missing = [{"velocity": lv["velocity"], "captured": lv["captured"], "planned": lv["planned"],
                "status": lv["status"]}
               for lv in view.levels() if lv["captured"] < lv["planned"]]
    if state == "finished" and not missing:
        return None
    return {"state": state, "missing_levels": missing}


def _describe_incomplete(inc: dict) -> str:
    levels = ", ".join(f"{m['velocity']:g} m/s {m['captured']}/{m['planned']}" for m in inc["missing_levels"])
    return f"state {inc['state']}" + (f"; levels short of images: {levels}" if levels else "")


def _velocity_line(summary: dict, reference_u_mps=None) -> str:
    return velocity_line(summary.get("velocity_source", "nominal"), summary.get("velocity_note", ""),
                         reference_u_mps)


def _f(value, fmt: str, width: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-".rjust(width)
    return format(value, fmt).rjust(width)


def _print_session(doc: dict, summary: dict | None, elapsed: float | None) -> None:
    from .batch import _print_table

    took = f" in {elapsed:.1f} s" if elapsed is not None else ""
    print(f"Session  {doc['folder']}  state {doc['state']}{took}"
          + (f" ({doc['reason']})" if doc.get("reason") else ""))
    print(f"Rig {doc['rig'] or '-'}   camera {doc['camera'] or '-'}   "
          f"{doc['captures']}/{doc['planned']} images, {doc['unusable']} unusable, "
          f"{doc['delay_trials']} delay probes, {doc['failed_attempts']} failed shots")
    from ..measurement import estimator_class

    est = doc["estimator"]
    # The MAQ pipeline runs for every estimator: its own value needs no second column.
    own = estimator_class(est["name"]).pipeline_value
    print(f"Estimator {est['name']} ({est['unit']})"
          + ("" if own else ": the calibration is fitted on its values"))
    if summary is not None and summary.get("velocity_source"):
        print(_velocity_line(summary, doc.get("reference_u_mps")))
    print()
    # The estimator's mean beside the MAQ's (the MAQ pipeline runs for every estimator).
    extra = "" if own else f"{est['name'] + ' [' + est['unit'] + ']':>20}"
    print(f" level [m/s]  dir  images  measured [m/s]  reference [m/s]  stable sd [mm/s]  delay [ms]"
          f"  MAQ mean [px]{extra}  status")
    for lv in doc["levels"]:
        status = lv["status"] + (f": {lv['reason']}" if lv["reason"] else "")
        value = "" if own else _f(lv["value_mean"], ".2f", 20)
        sd = lv.get("stable_sd_mps")
        print(f"{_f(lv['velocity'], '.3f', 12)}  {lv['direction']:<4}{lv['captured']:>4}/{lv['planned']:<4}"
              f"{_f(lv['measured_mean_mps'], '.4f', 14)}{_f(lv.get('reference_mean_mps'), '.4f', 17)}"
              f"{_f(None if sd is None else sd * 1000, '.2f', 18)}{_f(lv['delay_ms'], '.3f', 12)}"
              f"{_f(lv['maq_mean'], '.2f', 15)}{value}  {status}")
    print()
    if summary is not None:
        # The session folder is a dataset: the same table as 'blurmeter batch' prints.
        dataset = SimpleNamespace(root=Path(doc["folder"]) / "images", layout="session")
        # Each image was analysed as it was captured: the session's time is the rig's, not a rate.
        took = f"as captured (session {elapsed:.1f} s)" if elapsed else "as captured"
        _print_table(summary, dataset, Path(doc["folder"]), took)
        print()
    print(f"Session folder: {doc['folder']}")
