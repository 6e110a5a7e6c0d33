"""Read-only views of session folders: ``open_session``, ``list_sessions``, ``session show``."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .events import CaptureRecord, SessionError
from .plan import load_plan
from .runner import folder_is_locked
from .store import DB_NAME, PLAN_NAME, SessionStore, StoreError, capture_reference, column

__all__ = ["SessionView", "open_session", "list_sessions"]


class SessionView:
    """What a session folder holds; never writes (safe while the session runs)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        try:
            self.store = SessionStore(self.folder, readonly=True)
        except StoreError as exc:
            raise SessionError(str(exc), "state") from None
        self.plan = load_plan(self.folder / PLAN_NAME).as_recorded()

    @property
    def state(self) -> str:
        """``running``, ``interrupted``, ``finished`` or ``failed``.

        A session recorded as running whose runner holds no lock any more was killed: interrupted.
        """
        stored = self.store.session_row()["state"]
        if stored == "running" and not folder_is_locked(self.folder):
            return "interrupted"
        return stored

    @property
    def info(self) -> dict:
        return dict(self.store.session_row())

    def captures(self) -> list[CaptureRecord]:
        return [CaptureRecord.from_row(r) for r in self.store.captures()]

    def levels(self) -> list[dict]:
        """``{velocity, direction, planned, captured, failed, status, reason, delay_ms, maq_mean,
        value_mean, ...}``."""
        out = []
        rows = self.store.captures()
        for lv in self.store.levels():
            caps = [c for c in rows if c["level_index"] == lv["level_index"]]
            maqs = [c["maq"] for c in caps if not c["error"] and c["maq"] is not None]
            values = [v for v in (CaptureRecord.from_row(c).value for c in caps if not c["error"])
                      if math.isfinite(v)]
            measured = [c["measured_mps"] for c in caps]
            reference = [capture_reference(c)[0] for c in caps]
            out.append({
                "velocity": lv["velocity"], "direction": lv["direction"], "planned": lv["planned"],
                "captured": len(caps), "failed": lv["status"] == "failed", "status": lv["status"],
                "reason": lv["reason"], "delay_ms": lv["delay_ms"],
                "unusable": sum(1 for c in caps if c["error"]),
                "measured_mean_mps": sum(measured) / len(measured) if measured else math.nan,
                # The speed the calibration is fitted on (the slot speed at each shot) and the
                # level's readings while stable (docs/reference.md); None: not recorded.
                "reference_mean_mps": sum(reference) / len(reference) if reference else math.nan,
                "stable_n": column(lv, "stable_n"), "stable_mean_mps": column(lv, "stable_mean_mps"),
                "stable_sd_mps": column(lv, "stable_sd_mps"),
                "stable_window_s": column(lv, "stable_window_s"),
                "maq_mean": sum(maqs) / len(maqs) if maqs else math.nan,
                # Mean of the plan's estimator's measurable values (its unit: ``estimator.unit``).
                "value_mean": sum(values) / len(values) if values else math.nan,
            })
        return out

    def calibration(self) -> dict | None:
        """The stored ``summary.json`` document of the latest calibration, or None."""
        row = self.store.latest_calibration()
        if row is None:
            return None
        doc = json.loads(row["summary_json"])
        if row["error"]:
            doc.setdefault("calibration_error", row["error"])
        return doc

    def model(self):
        """The latest :class:`~blurmeter.calibration.CalibrationModel`, or None."""
        from ..calibration import CalibrationModel

        row = self.store.latest_calibration()
        if row is None or not row["model_json"]:
            return None
        return CalibrationModel.from_dict(json.loads(row["model_json"]), source=str(self.folder))

    def image_path(self, capture: CaptureRecord) -> Path:
        return self.folder / capture.file

    def delay_trials(self) -> list[dict]:
        return [dict(r) for r in self.store.table("delay_trials")]

    def attempts(self) -> list[dict]:
        return [dict(r) for r in self.store.table("attempts")]

    def log(self) -> list[dict]:
        return [dict(r) for r in self.store.table("log")]

    def integrity(self) -> str:
        return self.store.integrity()

    def to_dict(self) -> dict:
        """The ``session show --json`` document (docs/cli.md)."""
        info = self.info
        caps = self.store.captures()
        summary = self.calibration() or {}
        try:
            model = self.model()
        except ValueError:  # a damaged stored model: show the rest
            model = None
        return {
            "folder": str(self.folder), "name": info["name"], "state": self.state,
            "reason": info["reason"], "created_utc": info["created_utc"], "finished_utc": info["finished_utc"],
            "rig": info["rig_url"], "camera": info["camera_spec"], "banner": info["banner"],
            "captures": len(caps), "unusable": sum(1 for c in caps if c["error"]),
            "planned": self.plan.total_images,
            "levels": self.levels(), "calibration": summary.get("calibration"),
            # What the stored calibration is fitted on, and its reference's RMS uncertainty (m/s).
            "velocity_source": summary.get("velocity_source") if summary else None,
            "reference_u_mps": None if model is None else model.metrics.get("reference_u_mps"),
            "delay_trials": len(self.store.table("delay_trials")),
            "failed_attempts": len(self.store.table("attempts")),
            "estimator": self.estimator(),
            "schema_version": info["schema_version"],
            "units": {"velocity": "m/s", "measured_mean_mps": "m/s", "reference_mean_mps": "m/s",
                      "stable_mean_mps": "m/s", "stable_sd_mps": "m/s", "stable_window_s": "s",
                      "reference_u_mps": "m/s", "delay_ms": "ms", "maq_mean": "px",
                      "value_mean": self.estimator()["unit"]},
        }

    def estimator(self) -> dict:
        """The plan's estimator as run: ``{"name", "unit", "revision", "params"}``."""
        return self.plan.estimator_record()

    def close(self) -> None:
        self.store.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_session(folder) -> SessionView:
    """Open a session folder read-only (raises :class:`SessionError` if it is not one)."""
    return SessionView(folder)


def list_sessions(root="runs") -> list[Path]:
    """Session folders directly under ``root`` (or ``root`` itself), oldest first by name."""
    root = Path(root)
    if (root / DB_NAME).is_file():
        return [root]
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if (p / DB_NAME).is_file())
