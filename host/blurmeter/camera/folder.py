"""``folder:PATH``: a hot folder that tethering software writes into.

gphoto2 ``--capture-tethered``, digiCamControl and EOS Utility save every photo the camera takes
into a folder, some time after the shutter fires (transfer over USB takes a second or two) and
often in several writes. This plugin pairs each shutter event with the first *new, complete*
image file that appears after the session announced the shot (:meth:`Camera.expect`):

* *new*: not there when the camera was opened, and not paired or reported before;
* *complete*: non-empty, its size and modification time unchanged for ``settle_s`` seconds,
  and, for a JPEG, an end-of-image marker after its last scan (a file still being written fails
  that test, so it is not taken early);
* a file that appears while no shot is expected has no shutter event: it is ignored and logged
  (``on_log``) once, never paired with a later shot;
* a complete file that does not decode is a :class:`CameraError` of kind ``corrupt``, naming the
  file and the decoder's reason.

Hidden files and names without an image extension (``IMG_1.JPG.part``, ``.tmp``) are never
taken. The folder is polled every ``poll_s`` (no platform file-watch API needed). Times here are
wall-clock (files arrive in real time) even when the rig runs on simulated time.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..imageio import ImageReadError, is_image_path, read_image
from .base import Camera, CameraError, Frame, register_camera, take_options

_OPTIONS = {"settle_s": float, "poll_s": float, "recursive": bool}


class FolderCamera(Camera):
    """Pair shutter events with new complete image files in ``folder``."""

    name = "folder"

    def __init__(self, folder, *, settle_s: float = 0.3, poll_s: float = 0.05, recursive: bool = False,
                 rig=None, clock=time.monotonic, sleep=time.sleep):
        super().__init__()
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CameraError(f"hot folder {self.folder} does not exist or is not a folder; create it "
                              "and point the tethering software at it", "config")
        if settle_s < 0 or poll_s <= 0:
            raise CameraError("folder camera: settle_s must be >= 0 and poll_s > 0", "config")
        self.settle_s = float(settle_s)
        self.poll_s = float(poll_s)
        self.recursive = bool(recursive)
        self.rig = rig
        self._clock = clock
        self._sleep = sleep
        # path -> (size, mtime_ns, time the (size, mtime) was first seen)
        self._watch: dict[Path, tuple[int, int, float]] = {}
        self._done: set[Path] = set(self._list())  # files from before we opened are never taken
        self._expected_at: float | None = None
        self.orphans: list[Path] = []

    def describe(self) -> dict:
        return {"camera": self.name, "folder": str(self.folder), "settle_s": self.settle_s}

    def _list(self) -> list[Path]:
        try:
            entries = self.folder.rglob("*") if self.recursive else self.folder.iterdir()
            return sorted(p for p in entries
                          if not p.name.startswith(".") and is_image_path(p) and p.is_file())
        except FileNotFoundError:
            raise CameraError(f"hot folder {self.folder} disappeared", "device") from None
        except OSError as exc:
            raise CameraError(f"cannot list hot folder {self.folder}: {exc.strerror or exc}",
                              "device") from None

    def _scan(self, now: float) -> list[Path]:
        """Update the watch list; return new files that are complete, oldest first."""
        complete = []
        for path in self._list():
            if path in self._done:
                continue
            try:
                st = path.stat()
            except OSError:
                continue  # renamed or removed between listing and stat
            key = (st.st_size, st.st_mtime_ns)
            seen = self._watch.get(path)
            if seen is None or seen[:2] != key:
                self._watch[path] = (*key, now)
                seen = self._watch[path]
            if st.st_size > 0 and now - seen[2] >= self.settle_s and _looks_complete(path):
                complete.append((seen[2], path))
        return [p for _, p in sorted(complete)]

    def _orphan(self, path: Path) -> None:
        self._done.add(path)
        self._watch.pop(path, None)
        self.orphans.append(path)
        self.on_log("warning", f"image {path.name} arrived in the hot folder with no shutter event; "
                               "ignored")

    def expect(self) -> None:
        now = self._clock()
        for path in list(self._watch):
            if path not in self._done:
                self._orphan(path)
        for path in self._list():
            if path not in self._done:
                self._orphan(path)
        self._expected_at = now

    def capture(self, shot_event, timeout_s: float) -> Frame:
        if self._expected_at is None:
            self.expect()
        deadline = self._clock() + float(timeout_s)
        while True:
            now = self._clock()
            ready = self._scan(now)
            if ready:
                path = ready[0]
                self._done.add(path)
                self._watch.pop(path, None)
                self._expected_at = None
                return self._read(path, shot_event)
            if now >= deadline:
                self._expected_at = None
                pending = [p.name for p in self._watch if p not in self._done]
                hint = (f"; {', '.join(pending)} still being written" if pending else
                        "; is the tethering software saving into this folder?")
                raise CameraError(f"no complete image in {self.folder} within {timeout_s:g} s of shot "
                                  f"{getattr(shot_event, 'seq', '?')}{hint}", "timeout")
            self._sleep(self.poll_s)

    def _read(self, path: Path, shot_event) -> Frame:
        try:
            data = path.read_bytes()
            image = self.offload(read_image, path)  # the window decodes in its worker process
        except ImageReadError as exc:
            raise CameraError(f"image {path} for shot {getattr(shot_event, 'seq', '?')} is unusable: "
                              f"{exc.reason}", "corrupt") from None
        except OSError as exc:
            raise CameraError(f"cannot read {path}: {exc.strerror or exc}", "corrupt") from None
        t_s = self.rig.clock() if self.rig is not None else self._clock()
        return Frame(image=image, path=path, t_s=t_s, meta={"source_file": str(path)}, data=data,
                     suffix=path.suffix.lower())


def _looks_complete(path: Path) -> bool:
    """A JPEG still being written has no end-of-image marker after its last scan yet."""
    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return True
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError:
        return False
    last_sos = data.rfind(b"\xff\xda")
    return last_sos >= 0 and data.find(b"\xff\xd9", last_sos + 2) >= 0


def _open(arg: str, options: dict, rig=None) -> FolderCamera:
    if not arg:
        raise CameraError("the folder camera needs a path: folder:PATH", "config")
    return FolderCamera(arg, rig=rig, **take_options(options, _OPTIONS, "folder"))


register_camera("folder", _open, _OPTIONS)
