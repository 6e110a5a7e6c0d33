"""Helpers: run a small session against the simulated rig (sim://, the firmware's own logic)."""

import threading

import pytest

from blurmeter.camera import open_camera
from blurmeter.rig import open_rig
from blurmeter.session import Session, SessionError, open_session, parse_plan

#: Short shots: the simulated rig spends most of a shot in focus and release time.
FAST_RIG = "[rig]\nfocus_ms = 50\nrelease_ms = 20\n"


class Run:
    """A session run with its events recorded."""

    def __init__(self, plan_text, folder, url="sim://?speedup=max&seed=1", camera="sim", on_event=None,
                 rig_settings=FAST_RIG):
        self.plan = parse_plan(plan_text + "\n" + rig_settings)
        self.folder = folder
        self.url = url
        self.camera_spec = camera
        self.events = []
        self.hook = on_event
        self.error = None
        self.summary = None

    def _on_event(self, event):
        self.events.append(event)
        if self.hook is not None:
            self.hook(self, event)

    def kinds(self, kind):
        return [e.data for e in self.events if e.kind == kind]

    def start(self, resume=False, url=None):
        self.drv = open_rig(url or self.url)
        self.cam = open_camera(self.camera_spec, rig=self.drv, settings=self.plan.camera)
        if resume:
            self.session = Session.resume(self.folder, self.drv, self.cam, rig_url=url or self.url,
                                          camera_spec=self.camera_spec)
        else:
            self.session = Session.create(self.plan, self.drv, self.cam, out=self.folder, rig_url=self.url,
                                          camera_spec=self.camera_spec)
        try:
            self.summary = self.session.run(self._on_event)
        except SessionError as exc:
            self.error = exc
        finally:
            self.session.store.close()
            self.cam.close()
            self.drv.close()
        return self

    def view(self):
        return open_session(self.folder)


@pytest.fixture
def run_session(tmp_path):
    counter = iter(range(1000))

    def make(plan_text, **kw):
        return Run(plan_text, tmp_path / f"s{next(counter)}", **kw)

    return make


def check_folder(view):
    """The invariants every session folder keeps, whatever happened to it."""
    import hashlib

    assert view.integrity() == "ok"
    caps = view.store.captures()
    keys = [(c["level_index"], c["n"]) for c in caps]
    assert len(keys) == len(set(keys))
    for c in caps:
        data = (view.folder / c["file"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == c["sha256"]
    files = sorted(p.relative_to(view.folder).as_posix() for p in (view.folder / "images").rglob("*")
                   if p.is_file() and p.name != "manifest.csv")
    assert files == sorted(c["file"] for c in caps)   # no stray, no temp, no half-written file
    import csv

    with open(view.folder / "images" / "manifest.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted("images/" + r["path"] for r in rows) == sorted(c["file"] for c in caps)
    return caps


__all__ = ["Run", "check_folder", "FAST_RIG", "threading"]
