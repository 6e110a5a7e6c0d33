"""The camera interface every plugin implements, and finding a plugin by name.

A camera spec names a plugin and its options in one string, the way a rig port URL does:
``NAME[:ARG][?key=value&...]``, for example ``sim``, ``sim?exposure_s=0.01``,
``folder:/data/tether?settle_s=0.5``, ``opencv:0``. :func:`open_camera` parses it and opens the
plugin registered under ``NAME``.
"""

from __future__ import annotations

import math
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["Camera", "CameraError", "Frame", "open_camera", "register_camera", "camera_names",
           "parse_camera_spec"]


class CameraError(Exception):
    """A frame could not be obtained: timeout, corrupt file, device gone. The message says which.

    Attributes
    ----------
    kind : str
        Stable category: ``"timeout"``, ``"corrupt"``, ``"device"``, ``"config"``.
    """

    def __init__(self, message: str, kind: str = "device"):
        super().__init__(message)
        self.kind = kind


@dataclass
class Frame:
    """One image paired with the shutter event it belongs to.

    Attributes
    ----------
    image : ndarray
        Decoded pixels, H x W x 3 RGB or H x W grey, uint8.
    path : pathlib.Path or None
        The file the camera wrote (hot folder), None for frames that exist only in memory.
    t_s : float
        When the frame was obtained, seconds on the rig's clock (``drv.clock()``) when the camera
        has a rig, else ``time.monotonic()``.
    meta : dict
        Camera-specific facts worth recording (units in the key names).
    data : bytes or None
        The encoded file exactly as the camera produced it; the session stores these bytes
        unchanged (no re-encoding). None when only pixels exist (the session encodes a JPEG).
    suffix : str
        File suffix of ``data`` (``".jpg"``, ``".png"``, ...).
    """

    image: np.ndarray
    path: Path | None = None
    t_s: float = math.nan
    meta: dict = field(default_factory=dict)
    data: bytes | None = None
    suffix: str = ".jpg"


def _call(fn, *args):
    return fn(*args)


class Camera:
    """Base class of camera plugins.

    The session calls :meth:`expect` just before it arms the rig for one shot and
    :meth:`capture` once the rig reports the shot (``EVT,...,SHOT``). A plugin may log through
    ``self.on_log(level, text)`` (the session routes it to its event stream); it never prints.
    """

    #: Registry name (``sim``, ``folder``, ``opencv``).
    name = "camera"

    def __init__(self):
        self.on_log: Callable[[str, str], None] = lambda level, text: None
        #: How CPU-heavy pure work (``offload(fn, *args)``: a module-level function, picklable
        #: arguments) is run; here in the calling thread. The window runs it in its worker
        #: process, so that a frame rendered or decoded for a session does not hold the GUI
        #: process's interpreter lock (:mod:`blurmeter.gui._analysis_process`).
        self.offload: Callable = _call

    def expect(self) -> None:
        """A shot is about to be armed: anything the camera delivers before this is not its frame."""

    def capture(self, shot_event, timeout_s: float) -> Frame:  # pragma: no cover - interface
        """Return the frame of ``shot_event`` or raise :class:`CameraError` after ``timeout_s``."""
        raise NotImplementedError

    def describe(self) -> dict:
        """Settings worth recording with the data (plugin name and options)."""
        return {"camera": self.name}

    def close(self) -> None:
        """Release the device; idempotent."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_REGISTRY: dict[str, Callable[..., Camera]] = {}
_OPTION_NAMES: dict[str, frozenset] = {}


def register_camera(name: str, factory: Callable[..., Camera], options=()) -> None:
    """Make ``factory(arg, options, rig=...)`` available as camera spec ``name``.

    ``options`` names the settings the plugin understands: those are taken from a plan's
    ``[camera]`` table, the others there are only recorded with the data.
    """
    _REGISTRY[name] = factory
    _OPTION_NAMES[name] = frozenset(options)


def camera_names() -> list[str]:
    """Names of the registered camera plugins."""
    return sorted(_REGISTRY)


def parse_camera_spec(spec: str) -> tuple[str, str, dict[str, str]]:
    """Split ``NAME[:ARG][?k=v&...]`` into ``(name, arg, options)``.

    ``ARG`` may itself contain ``:`` (a Windows path such as ``folder:C:/tether``).
    """
    if not isinstance(spec, str) or not spec.strip():
        raise CameraError("empty camera spec; use one of " + ", ".join(camera_names()), "config")
    text = spec.strip()
    query = ""
    if "?" in text:
        text, query = text.split("?", 1)
    name, _, arg = text.partition(":")
    options: dict[str, str] = {}
    for key, value in urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=False):
        if key in options:
            raise CameraError(f"camera option {key!r} given twice in {spec!r}", "config")
        options[key] = value
    return name.strip().lower(), arg, options


def open_camera(spec: str, rig=None, settings: dict | None = None, **overrides) -> Camera:
    """Open the camera described by ``spec``.

    Parameters
    ----------
    spec : str
        ``sim``, ``folder:PATH``, ``opencv:INDEX_OR_FILE``, each with optional ``?key=value``
        options (see docs/sessions.md).
    rig : RigDriver, optional
        The open rig; the ``sim`` camera needs it (``rig.simulator`` holds the truth it renders).
    settings : dict, optional
        A plan's ``[camera]`` table: the keys the plugin knows are applied unless the spec sets
        them too (the command line is more specific); the rest (``iso``, ``aperture``...) are
        only recorded.
    **overrides
        Options that take precedence over the spec's query (e.g. from a plan's ``[camera]``).

    Raises
    ------
    CameraError
        Unknown plugin name, bad option, or the device cannot be opened.
    """
    _load_builtin()
    name, arg, options = parse_camera_spec(spec)
    if name not in _REGISTRY:
        raise CameraError(f"unknown camera {name!r} in {spec!r}; known cameras: "
                          + ", ".join(camera_names()), "config")
    for key, value in (settings or {}).items():
        if key in _OPTION_NAMES.get(name, ()) and key not in options:
            options[key] = value
    options.update({k: v for k, v in overrides.items() if v is not None})
    return _REGISTRY[name](arg, options, rig=rig)


def _load_builtin() -> None:
    # Importing the plugin modules registers them; done lazily so `import blurmeter.camera`
    # stays cheap and a plugin's optional dependency cannot break the others.
    from . import folder, opencv, sim  # noqa: F401


def take_options(options: dict, spec: dict[str, type], plugin: str) -> dict:
    """Convert string options to the types in ``spec``; unknown keys are refused by name."""
    unknown = sorted(set(options) - set(spec))
    if unknown:
        raise CameraError(f"unknown option(s) {', '.join(unknown)} for the {plugin} camera; "
                          f"known: {', '.join(sorted(spec))}", "config")
    out = {}
    for key, value in options.items():
        kind = spec[key]
        if not isinstance(value, str):
            out[key] = value
            continue
        try:
            if kind is bool:
                if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError
                out[key] = value.lower() in ("1", "true", "yes")
            else:
                out[key] = kind(value)
        except ValueError:
            raise CameraError(f"{plugin} camera option {key}={value!r} is not a {kind.__name__}",
                              "config") from None
    return out
