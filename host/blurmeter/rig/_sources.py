"""Where ``sim://`` and ``simavr://`` find the firmware sources and build them.

Three places, first match wins:

1. ``$BLURMETER_FIRMWARE``: a ``firmware/`` folder (a checkout's, or one being edited);
2. the checkout this package runs from (``pip install -e .``, or ``host/`` on the path):
   ``<checkout>/firmware``, built into ``<checkout>/build/`` as ``make`` does;
3. the copy inside an installed wheel (``blurmeter/_firmware/``: the firmware sources, the
   simavr harness and the Makefile, put there by ``setup.py``), built on first use into the
   per-user cache (``$XDG_CACHE_HOME/blurmeter``, default ``~/.cache/blurmeter``), since an
   installed package's folder may not be writable.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["firmware_dir", "is_packaged", "user_cache", "make_root", "MissingFirmware"]

_PKG = Path(__file__).resolve().parents[1]          # .../blurmeter
PACKAGED = _PKG / "_firmware"                        # a wheel's copy (Makefile + firmware/)
CHECKOUT = _PKG.parents[1]                           # <checkout> when run from host/


class MissingFirmware(Exception):
    """No firmware sources anywhere (the message says where it looked)."""


def _has_core(fw: Path) -> bool:
    return (fw / "lib" / "bm_core" / "rig.cpp").is_file()


def firmware_dir() -> Path:
    """The ``firmware/`` folder to build from."""
    env = os.environ.get("BLURMETER_FIRMWARE")
    if env:
        if not _has_core(Path(env)):
            raise MissingFirmware(f"BLURMETER_FIRMWARE={env} has no lib/bm_core/rig.cpp; point it "
                                  "at a blurmeter checkout's firmware/ folder")
        return Path(env)
    for fw in (CHECKOUT / "firmware", PACKAGED / "firmware"):
        if _has_core(fw):
            return fw
    raise MissingFirmware(
        f"the firmware sources are neither in a checkout ({CHECKOUT / 'firmware'}) nor in the "
        f"package ({PACKAGED / 'firmware'}); reinstall blurmeter, or set BLURMETER_FIRMWARE to a "
        "checkout's firmware/ folder")


def is_packaged(fw: Path) -> bool:
    """True for the wheel's read-only copy (build outputs then go to the user cache)."""
    try:
        return fw.resolve().is_relative_to(PACKAGED.resolve())
    except OSError:
        return False


def user_cache(*parts: str) -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base, "blurmeter", *parts)


def make_root() -> Path:
    """A folder holding ``Makefile`` and ``firmware/`` where ``make`` may write ``build/``.

    A checkout (or ``$BLURMETER_FIRMWARE``'s parent when it has the Makefile) is used as it is;
    the wheel's copy is copied once per content into the user cache (a changed package gets a
    new copy, so a stale build is never run)."""
    fw = firmware_dir()
    if not is_packaged(fw):
        if (fw.parent / "Makefile").is_file():
            return fw.parent
        raise MissingFirmware(f"simavr:// builds with the Makefile beside {fw}, which is missing")
    digest = hashlib.sha256()
    files = sorted(p for p in PACKAGED.rglob("*") if p.is_file())
    for p in files:
        digest.update(str(p.relative_to(PACKAGED)).encode() + b"\0" + p.read_bytes())
    dest = user_cache(f"firmware-{digest.hexdigest()[:16]}")
    if (dest / "Makefile").is_file():
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".firmware-", dir=dest.parent))
    try:
        for p in files:
            target = tmp / p.relative_to(PACKAGED)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, target)
        try:
            os.replace(tmp, dest)  # another process may have won the race: use theirs
        except OSError:
            if not (dest / "Makefile").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest
