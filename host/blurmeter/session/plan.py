"""Session plans: what to measure, read from TOML (``tomllib``) and written back as run.

A plan is a :class:`Plan` dataclass. :func:`load_plan` / :func:`parse_plan` validate every key
and refuse unknown ones by name, so a typo (``per_levle``) is an error, not a silent default.
``docs/sessions.md`` lists every key.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = ["Plan", "PlanError", "load_plan", "parse_plan", "AutoDelay"]


class PlanError(ValueError):
    """The plan file is malformed; the message names the key and the file."""


_DIRECTIONS = ("CW", "CCW", "alternate")
_ON_UNSTABLE = ("skip", "stop")
_RIG_TUNE = ("auto", "never")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class AutoDelay:
    """Settings of the automatic trigger delay (``[auto_delay]``; see docs/sessions.md §5).

    Attributes
    ----------
    initial_ms : float or None
        First delay tried at the first moving level; None uses the rig's current ``delay_ms``.
    tolerance_px : float
        The marker counts as centred when its centre is within this many px of the crop centre
        along the motion.
    max_tries : int
        Probe shots per level before the level fails ("delay did not converge").
    search_step_mm : float
        When the marker is not in the frame at all, the delay steps back and forth in
        marker-travel steps of this size (converted to ms with the measured speed); keep it below
        the frame's width at the marker plane.
    px_per_mm : float
        First guess of the image scale at the marker plane; the tuner measures the real
        response after two probes, so a rough value only costs a probe.
    cw_motion : {"left", "right"}
        First guess of the image direction of a clockwise rod (learnt like ``px_per_mm``).
    """

    initial_ms: float | None = None
    tolerance_px: float = 2.0
    max_tries: int = 8
    search_step_mm: float = 120.0
    px_per_mm: float = 4.2
    cw_motion: str = "left"


@dataclass(frozen=True)
class Plan:
    """A calibration session plan. Units: m/s, ms, s, px (in the names)."""

    name: str = "sweep"
    levels: tuple = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    per_level: int = 10
    direction: str = "CW"
    delay_ms: Any = "auto"            # "auto", a number, or {level: ms}
    settle_timeout_s: float = 60.0
    on_unstable: str = "skip"
    shot_timeout_s: float = 10.0      # shutter event -> image, per shot
    retries: int = 2                  # extra attempts per image after no image / corrupt / lost shot
    reconnect_timeout_s: float = 60.0  # port lost: wait this long for it to come back, then stop
    marker_check_px: float = 10.0     # images whose marker is further from the crop centre are flagged; 0 = off
    degree: int = 2
    max_velocity: float = 0.7
    #: What the calibration is fitted on: the "reference" speed measured at each shot (default)
    #: or the "nominal" level (the paper's; docs/reference.md).
    velocity: str = "reference"
    auto_delay: AutoDelay = AutoDelay()
    rig: dict = field(default_factory=dict)
    #: ``[rig] tune``: "auto" (the default) runs the board's TUNE before the first level when it
    #: has no valid record (``#TUNE,NONE|BAD``), so the speed reference holds to its tuned figures
    #: (docs/firmware.md); "never" leaves the motor model as the board has it.
    rig_tune: str = "auto"
    camera: dict = field(default_factory=dict)
    pipeline: dict = field(default_factory=dict)
    estimator: str = "maq"            # blur estimator the calibration is fitted on (docs/estimators.md)
    estimator_params: dict = field(default_factory=dict)  # its own parameters (``params()``)
    #: The estimator's revision the captures are measured with: written into the plan as run by
    #: the session (never set by hand); None for a plan not run yet (the installed revision).
    estimator_revision: int | None = None

    # -- derived ----------------------------------------------------------------------------
    def direction_for(self, index: int) -> str:
        """Rotation direction of level ``index`` (``alternate`` starts with CW)."""
        if self.direction == "alternate":
            return "CW" if index % 2 == 0 else "CCW"
        return self.direction

    def fixed_delay_for(self, velocity: float) -> float | None:
        """The plan's delay for a level in ms, or None when it is ``auto``."""
        if self.delay_ms == "auto":
            return None
        if isinstance(self.delay_ms, dict):
            for key, value in self.delay_ms.items():
                if abs(float(key) - velocity) < 1e-9:
                    return float(value)
            raise PlanError(f"delay_ms has no entry for level {velocity:g} m/s")
        return float(self.delay_ms)

    def pipeline_options(self):
        """The :class:`~blurmeter.pipeline.PipelineOptions` of ``[pipeline]``."""
        from ..pipeline import resolve_options

        preset = self.pipeline.get("preset", "reference")
        options = dict(self.pipeline.get("options", {}))
        try:
            return resolve_options(preset, **options)
        except (ValueError, TypeError) as exc:
            raise PlanError(f"[pipeline]: {exc}") from None

    def make_estimator(self, options=None):
        """The plan's :class:`~blurmeter.estimators.Estimator` (on ``options``' crop)."""
        from ..estimators import EstimatorError, get_estimator

        options = options if options is not None else self.pipeline_options()
        params = {} if self.estimator == "maq" else dict(self.estimator_params)
        try:
            return get_estimator(self.estimator, options, **params)
        except (EstimatorError, ValueError) as exc:
            raise PlanError(str(exc)) from None     # the registry's message names the estimator

    def estimator_record(self, options=None) -> dict:
        """``{"name", "unit", "revision", "params"}`` as summaries and model files record the
        estimator (the revision the session recorded, else the installed one)."""
        record = self.make_estimator(options).record()
        if self.estimator_revision is not None:
            record["revision"] = self.estimator_revision
        return record

    def as_run(self) -> "Plan":
        """The plan as a session runs it now: with the installed estimator's revision."""
        from dataclasses import replace

        return replace(self, estimator_revision=int(self.make_estimator().revision))

    def as_recorded(self) -> "Plan":
        """A session folder's plan: one without ``estimator_revision`` was run before revisions
        were recorded, i.e. with revision 1."""
        from dataclasses import replace

        return self if self.estimator_revision is not None else replace(self, estimator_revision=1)

    def with_camera_exposure(self, camera_info: dict) -> tuple["Plan", str | None]:
        """The plan with the camera's exposure time as the estimator's ``exposure_s`` when the
        estimator takes one and ``[estimator_params]`` does not set it (a plan value wins),
        and a note saying so; ``(self, note)`` when the estimator takes one that neither
        sets (it keeps its default: worth a warning); ``(self, None)`` otherwise.

        blur-length's flicker kernel spans ``flicker_hz × exposure_s`` periods: its default
        1/60 s is wrong for a camera that exposes otherwise, and the camera knows its own.
        """
        from dataclasses import replace

        from ..estimators import estimator_param_names

        exposure = (camera_info or {}).get("exposure_s")
        if self.estimator == "maq" or "exposure_s" in self.estimator_params:
            return self, None
        if "exposure_s" not in (estimator_param_names(self.estimator) or ()):
            return self, None
        if isinstance(exposure, bool) or not isinstance(exposure, (int, float)) or \
                not (math.isfinite(exposure) and exposure > 0):
            default = self.make_estimator().params().get("exposure_s")
            return self, (f"estimator {self.estimator}: the camera does not report its exposure time, "
                          f"so exposure_s keeps its default {default:g} s; set [estimator_params] "
                          "exposure_s to the camera's")
        params = {**self.estimator_params, "exposure_s": float(exposure)}
        note = (f"estimator {self.estimator}: exposure_s = {float(exposure):g} s from the camera "
                "([estimator_params] does not set it); recorded in the plan")
        return replace(self, estimator_params=params), note

    @property
    def total_images(self) -> int:
        return len(self.levels) * self.per_level

    # -- TOML -------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        doc = {f.name: getattr(self, f.name) for f in fields(self)}
        doc["levels"] = list(self.levels)
        doc["auto_delay"] = {f.name: getattr(self.auto_delay, f.name) for f in fields(AutoDelay)
                             if getattr(self.auto_delay, f.name) is not None}
        return doc

    def to_toml(self) -> str:
        """The plan as TOML that :func:`parse_plan` reads back to an equal plan."""
        doc = self.to_dict()
        if doc["estimator_revision"] is None:
            del doc["estimator_revision"]
        tables = {k: doc.pop(k) for k in ("auto_delay", "rig", "camera", "pipeline", "estimator_params")}
        if not tables["estimator_params"]:
            del tables["estimator_params"]
        delay = doc.pop("delay_ms")
        lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items()]
        if isinstance(delay, dict):
            tables = {"delay_ms": {str(k): v for k, v in delay.items()}, **tables}
        else:
            lines.append(f"delay_ms = {_toml_value(delay)}")
        for name, table in tables.items():
            lines.append("")
            lines.append(f"[{name}]")
            nested = {k: v for k, v in table.items() if isinstance(v, dict)}
            for k, v in table.items():
                if not isinstance(v, dict):
                    lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
            for k, v in nested.items():
                lines.append("")
                lines.append(f"[{name}.{_toml_key(k)}]")
                lines.extend(f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items())
        return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key.replace('"', '\\"') + '"'


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise PlanError(f"a plan value must be finite, got {value}")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise PlanError(f"cannot write {value!r} to TOML")


def load_plan(path) -> Plan:
    """Read and validate a plan file.

    Raises
    ------
    PlanError
        Missing file, invalid TOML (with TOML's line/column) or a bad key, naming the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanError(f"plan file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"cannot read plan {path}: {exc}") from None
    return parse_plan(text, source=str(path))


def parse_plan(text: str, *, source: str = "plan") -> Plan:
    """Parse plan TOML text (see :func:`load_plan`)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{source}: not valid TOML: {exc}") from None
    try:
        return _from_dict(doc)
    except PlanError as exc:
        raise PlanError(f"{source}: {exc}") from None


def _number(doc, key, *, lo=None, integer=False, positive=False):
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        raise PlanError(f"{key} must be {'an integer' if integer else 'a number'}, got {value!r}")
    if not math.isfinite(value) or (lo is not None and value < lo) or (positive and value <= 0):
        bound = "> 0" if positive else f">= {lo}"
        raise PlanError(f"{key} must be {bound}, got {value!r}")
    return value if integer else float(value)


def _levels(value) -> tuple:
    from ..sim import SimulationError, parse_levels

    if isinstance(value, str):
        try:
            return tuple(parse_levels(value))
        except SimulationError as exc:
            raise PlanError(f"levels: {exc}") from None
    if isinstance(value, list) and value:
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise PlanError(f"levels must be speeds >= 0 in m/s, got {v!r}")
            out.append(float(v))
        if len({round(v, 9) for v in out}) != len(out):
            raise PlanError(f"levels has duplicates: {value}")
        return tuple(out)
    raise PlanError(f"levels must be 'start:stop:step' or a non-empty list of m/s, got {value!r}")


#: Highest calibration degree a plan may ask for (the CLI's --degree range).
MAX_DEGREE = 5


def _check_rig_setting(key: str, value) -> None:
    """A firmware setting's range, known before the port opens (blurmeter.rig.settings); a key
    the host does not know is left to the board (it refuses it before the session folder is made)."""
    from ..rig.settings import check_value, setting

    try:
        setting(key)
    except KeyError:
        return
    if key.lower() == "speed":
        raise PlanError("[rig] speed: the levels set the speed; a [rig] table holds settings only")
    try:
        check_value(key, repr(float(value)) if isinstance(value, float) else str(value))
    except ValueError as exc:
        raise PlanError(f"[rig] {exc}") from None


def _from_dict(doc: dict) -> Plan:
    known = {f.name for f in fields(Plan)}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise PlanError(f"unknown key(s) {', '.join(unknown)}; known keys: {', '.join(sorted(known))}")
    kw: dict[str, Any] = {}
    if "name" in doc:
        if not isinstance(doc["name"], str) or not _NAME.match(doc["name"]):
            raise PlanError(f"name must be 1-64 letters, digits, '_', '-' or '.', got {doc['name']!r}")
        kw["name"] = doc["name"]
    if "levels" in doc:
        kw["levels"] = _levels(doc["levels"])
    for key, integer, lo, positive in (("per_level", True, 1, False), ("retries", True, 0, False),
                                       ("degree", True, 0, False), ("settle_timeout_s", False, None, True),
                                       ("shot_timeout_s", False, None, True),
                                       ("reconnect_timeout_s", False, 0, False),
                                       ("marker_check_px", False, 0, False),
                                       ("max_velocity", False, None, True)):
        if key in doc:
            kw[key] = _number(doc, key, lo=lo, integer=integer, positive=positive)
    if "direction" in doc:
        if doc["direction"] not in _DIRECTIONS:
            raise PlanError(f"direction must be one of {', '.join(_DIRECTIONS)}, got {doc['direction']!r}")
        kw["direction"] = doc["direction"]
    if "velocity" in doc:
        if doc["velocity"] not in ("reference", "nominal"):
            raise PlanError(f"velocity must be \"reference\" (the speed measured at each shot) or "
                            f"\"nominal\" (the level), got {doc['velocity']!r}")
        kw["velocity"] = doc["velocity"]
    if "on_unstable" in doc:
        if doc["on_unstable"] not in _ON_UNSTABLE:
            raise PlanError(f"on_unstable must be skip or stop, got {doc['on_unstable']!r}")
        kw["on_unstable"] = doc["on_unstable"]
    if "delay_ms" in doc:
        kw["delay_ms"] = _delay(doc["delay_ms"])
    if "auto_delay" in doc:
        kw["auto_delay"] = _auto_delay(doc["auto_delay"])
    if "estimator" in doc:
        if not isinstance(doc["estimator"], str):
            raise PlanError(f"estimator must be an estimator's name, got {doc['estimator']!r}")
        kw["estimator"] = doc["estimator"]
    if "estimator_revision" in doc:
        kw["estimator_revision"] = _number(doc, "estimator_revision", lo=1, integer=True)
    for key in ("rig", "camera", "pipeline", "estimator_params"):
        if key in doc:
            if not isinstance(doc[key], dict):
                raise PlanError(f"[{key}] must be a table")
            kw[key] = dict(doc[key])
    if "pipeline" in kw:
        extra = sorted(set(kw["pipeline"]) - {"preset", "options"})
        if extra:
            raise PlanError(f"[pipeline] takes preset and [pipeline.options], not {', '.join(extra)}")
    if "tune" in kw.get("rig", {}):
        tune = kw["rig"].pop("tune")
        if tune not in _RIG_TUNE:
            raise PlanError(f"[rig] tune must be \"auto\" or \"never\", got {tune!r}")
        kw["rig_tune"] = tune
    for key, value in kw.get("rig", {}).items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise PlanError(f"[rig] {key} must be a number (a firmware setting), got {value!r}")
        _check_rig_setting(key, value)
    plan = Plan(**kw)
    if isinstance(plan.delay_ms, dict):
        for v in plan.levels:
            plan.fixed_delay_for(v)  # every level needs an entry
    if plan.estimator_params and plan.estimator == "maq":
        raise PlanError("[estimator_params]: the maq estimator takes no parameters (its settings are "
                        "[pipeline]); set estimator = \"NAME\" for the estimator they belong to")
    for key, value in plan.estimator_params.items():
        if isinstance(value, dict):
            raise PlanError(f"[estimator_params] {key} must be a value, not a table")
    # A plan that can never calibrate is refused now, not after the whole sweep.
    if plan.degree > MAX_DEGREE:
        raise PlanError(f"degree must be 1..{MAX_DEGREE} (as blurmeter calibrate --degree; 0 = no "
                        f"calibration), got {plan.degree}")
    if plan.degree and len(plan.levels) < plan.degree + 1:
        raise PlanError(f"{len(plan.levels)} level(s) cannot calibrate a degree-{plan.degree} fit: it "
                        f"needs at least {plan.degree + 1} levels (add levels, lower degree, or "
                        "degree = 0 for images without a calibration)")
    # Validates preset, options, the estimator's name and parameters now, not mid-session.
    plan.make_estimator(plan.pipeline_options())
    return plan


def _delay(value):
    if value == "auto":
        return "auto"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not (math.isfinite(value) and 0 <= value <= 60000):
            raise PlanError(f"delay_ms must be 0..60000 ms, got {value!r}")
        return float(value)
    if isinstance(value, dict):
        out = {}
        for key, ms in value.items():
            try:
                level = float(key)
            except ValueError:
                raise PlanError(f"delay_ms table key {key!r} is not a speed in m/s") from None
            out[f"{level:g}"] = _delay(ms)
            if out[f"{level:g}"] == "auto":
                raise PlanError("delay_ms table values must be numbers of ms")
        return out
    raise PlanError(f"delay_ms must be \"auto\", a number of ms or a table {{level = ms}}, got {value!r}")


def _auto_delay(value) -> AutoDelay:
    if not isinstance(value, dict):
        raise PlanError("[auto_delay] must be a table")
    known = {f.name for f in fields(AutoDelay)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise PlanError(f"[auto_delay] unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    kw = {}
    if "initial_ms" in value:
        kw["initial_ms"] = _number(value, "initial_ms", lo=0)
    if "tolerance_px" in value:
        kw["tolerance_px"] = _number(value, "tolerance_px", positive=True)
    if "max_tries" in value:
        kw["max_tries"] = _number(value, "max_tries", lo=1, integer=True)
    for key in ("search_step_mm", "px_per_mm"):
        if key in value:
            kw[key] = _number(value, key, positive=True)
    if "cw_motion" in value:
        if value["cw_motion"] not in ("left", "right"):
            raise PlanError(f"[auto_delay] cw_motion must be left or right, got {value['cw_motion']!r}")
        kw["cw_motion"] = value["cw_motion"]
    return AutoDelay(**kw)
