"""The firmware's own ``bm::Rig`` as a shared library, built on first use and loaded with ctypes.

The simulated rig runs ``firmware/lib/bm_core`` itself, so ``sim://`` answers byte for byte like
the board. The library is compiled with the host's C++ compiler (``g++``, or ``$CXX``) from the
sources (a checkout's, or the copy an installed wheel carries: :mod:`blurmeter.rig._sources`)
plus the thin C shim next to this file, and cached under ``build/simrig/`` of the checkout (for
a wheel: ``~/.cache/blurmeter/simrig``; or ``$BLURMETER_SIMRIG_CACHE``), keyed by a hash of every source and flag, so
a change to the firmware rebuilds it and an unchanged one loads in milliseconds.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

from ..errors import RigError

__all__ = ["CoreBuildError", "firmware_root", "load_core"]

_HERE = Path(__file__).resolve().parent
_SHIM = _HERE / "shim.cpp"
_FLAGS = ["-O2", "-std=gnu++11", "-shared", "-fPIC", "-w"]
_lock = threading.Lock()
_loaded: dict[str, ctypes.CDLL] = {}


class CoreBuildError(RigError):
    """The firmware library for ``sim://`` could not be found or compiled."""


def firmware_root() -> Path:
    """The ``firmware/`` folder: ``$BLURMETER_FIRMWARE``, the checkout's, or the wheel's copy
    (:mod:`blurmeter.rig._sources`)."""
    from .._sources import MissingFirmware, firmware_dir

    try:
        return firmware_dir()
    except MissingFirmware as exc:
        raise CoreBuildError(f"sim:// runs the firmware's bm_core sources, but {exc}") from None


def _sources(fw: Path) -> list[Path]:
    return sorted((fw / "lib" / "bm_core").glob("*.cpp")) + [_SHIM]


def _headers(fw: Path) -> list[Path]:
    return sorted(
        list((fw / "lib" / "bm_core").glob("*.h"))
        + list((fw / "include").glob("*.h"))
        + [fw / "test" / "host" / "fake_hal.h"]
    )


def _cache_dir(fw: Path) -> Path:
    from .._sources import is_packaged, user_cache

    env = os.environ.get("BLURMETER_SIMRIG_CACHE")
    if env:
        return Path(env)
    # An installed package's folder may be read-only: its builds go to the user's cache.
    return user_cache("simrig") if is_packaged(fw) else fw.parent / "build" / "simrig"


def _build(fw: Path) -> Path:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not cxx:
        raise CoreBuildError("sim:// compiles the firmware's bm_core with g++, which is not installed "
                             "(Debian: apt-get install g++)")
    digest = hashlib.sha256()
    for path in _sources(fw) + _headers(fw):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    digest.update(" ".join([cxx] + _FLAGS).encode())
    out_dir = _cache_dir(fw)
    lib = out_dir / f"bmcore-{digest.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    out_dir.mkdir(parents=True, exist_ok=True)
    includes = [f"-I{fw / 'include'}", f"-I{fw / 'lib' / 'bm_core'}", f"-I{fw / 'test' / 'host'}"]
    # Built under a temporary name and renamed: concurrent test processes never load half a file.
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    cmd = [cxx, *_FLAGS, *includes, *map(str, _sources(fw)), "-o", tmp]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise CoreBuildError("compiling the firmware's bm_core for sim:// failed:\n"
                                 + (done.stderr or done.stdout)[-3000:])
        os.replace(tmp, lib)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


def _bind(dll: ctypes.CDLL) -> ctypes.CDLL:
    vp, u32, i = ctypes.c_void_p, ctypes.c_uint32, ctypes.c_int
    sig = {
        "bm_new": ([], vp), "bm_free": ([vp], None), "bm_begin": ([vp, u32], None),
        "bm_byte": ([vp, ctypes.c_char, u32], None), "bm_poll": ([vp, u32], None),
        "bm_button": ([vp, i, u32], None), "bm_edge": ([vp, u32], i), "bm_release": ([vp, u32], i),
        "bm_shutter_fired": ([vp, u32], None), "bm_duty": ([vp], i), "bm_ccw": ([vp], i),
        "bm_focus": ([vp], i), "bm_laser": ([vp], i),
        "bm_shutter_pending": ([vp, ctypes.POINTER(u32), ctypes.POINTER(u32)], i),
        "bm_take_line": ([vp, ctypes.c_char_p, i], i),
        "bm_motor": ([vp, ctypes.c_int32, i, i], i),
        "bm_eeprom": ([vp, ctypes.c_char_p, i, i], i),
        "bm_record": ([vp, ctypes.c_int32, i, i], i),
    }
    for name, (args, res) in sig.items():
        fn = getattr(dll, name)
        fn.argtypes = args
        fn.restype = res
    return dll


def load_core() -> ctypes.CDLL:
    """The compiled firmware library (built once per source version, then cached)."""
    fw = firmware_root()
    with _lock:
        key = str(fw)
        if key not in _loaded:
            _loaded[key] = _bind(ctypes.CDLL(str(_build(fw))))
        return _loaded[key]
