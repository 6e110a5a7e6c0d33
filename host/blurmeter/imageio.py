"""Reading rig photographs into numpy arrays, with specific failure reasons.

Every reader in the project goes through :func:`read_image`, so a broken
file in a 110-image batch is reported with one clear reason (missing,
permission denied, empty, not an image, corrupt, truncated JPEG,
unsupported format) instead of an OpenCV ``None`` three calls later.

The file is read as bytes and decoded with ``cv2.imdecode``; OpenCV's own
``imread`` cannot open non-ASCII paths on every platform and says nothing
about why a read failed.

Orientation: EXIF orientation tags are **ignored** (pixels are returned as
stored), as MATLAB's ``imread`` does; the scan-line pipeline is direction
dependent, so silently rotating camera images would change the measurement.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

__all__ = ["IMAGE_EXTENSIONS", "ImageReadError", "read_image", "is_image_path", "image_format",
           "training_format"]

#: File extensions (lower case, with the dot) that count as images when a
#: folder is scanned. Matching is case-insensitive; see :func:`is_image_path`.
IMAGE_EXTENSIONS = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tif", ".tiff"})

# Content signatures: the decision "what is this file" is made from its bytes,
# not its name, so a PNG saved as .jpg still reads and a text file named
# .jpg is reported as "not an image".
_SUPPORTED_SIGNATURES = (
    (b"\xff\xd8\xff", "JPEG"),
    (b"\x89PNG\r\n\x1a\n", "PNG"),
    (b"GIF87a", "GIF"),
    (b"GIF89a", "GIF"),
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"BM", "BMP"),
)
# Recognisable image formats that the project does not accept.
_UNSUPPORTED_SIGNATURES = (
    (b"\x00\x00\x00\x0cjP  ", "JPEG 2000"),
    (b"\xff\x4f\xff\x51", "JPEG 2000 codestream"),
    (b"8BPS", "Photoshop PSD"),
    (b"II+\x00", "BigTIFF"),
    (b"MM\x00+", "BigTIFF"),
    (b"%PDF", "PDF"),
    (b"\x76\x2f\x31\x01", "OpenEXR"),
    (b"qoif", "QOI"),
)


class ImageReadError(Exception):
    """An image file could not be turned into pixels.

    Attributes
    ----------
    path : pathlib.Path
        The file that failed.
    reason : str
        Human-readable, specific reason (for example ``"truncated JPEG: ..."``).
    kind : str
        Stable machine-readable category: one of ``"missing"``,
        ``"permission"``, ``"not-a-file"``, ``"empty"``, ``"not-an-image"``,
        ``"corrupt"``, ``"truncated"``, ``"unsupported"``, ``"io"``.
    """

    def __init__(self, path, reason: str, kind: str = "corrupt"):
        self.path = Path(path)
        self.reason = reason
        self.kind = kind
        super().__init__(f"cannot read image {self.path}: {reason}")

    def __reduce__(self):  # keeps the error picklable for process pools
        return (type(self), (self.path, self.reason, self.kind))


def is_image_path(path) -> bool:
    """Return True if ``path`` has one of :data:`IMAGE_EXTENSIONS` (any case)."""
    return Path(path).suffix.lower() in IMAGE_EXTENSIONS


_FORMAT_BY_EXTENSION = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".bmp": "BMP",
                        ".gif": "GIF", ".tif": "TIFF", ".tiff": "TIFF"}


def image_format(path) -> str | None:
    """The image format a file name stands for (``"JPEG"``, ``"PNG"``, ...), None if unknown.

    Compression matters to the measurement: the same frames gave ~1.45 px more MAQ
    as PNG than as JPEG (≈ 0.045 m/s), so a model records the format it was trained on.
    """
    return _FORMAT_BY_EXTENSION.get(Path(path).suffix.lower())


def training_format(paths) -> str | None:
    """The one format of a set of images, ``"mixed"`` if several, None if none is known."""
    formats = {f for f in (image_format(p) for p in paths) if f is not None}
    if not formats:
        return None
    return formats.pop() if len(formats) == 1 else "mixed"


def _sniff(data: bytes) -> tuple[str | None, bool]:
    """Return (format name, supported) from the first bytes, or (None, False)."""
    for sig, name in _SUPPORTED_SIGNATURES:
        if data.startswith(sig):
            return name, True
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "WebP", False
    if data[4:12] in (b"ftypheic", b"ftypheix", b"ftypmif1", b"ftypavif", b"ftyphevc"):
        return "HEIF/AVIF", False
    for sig, name in _UNSUPPORTED_SIGNATURES:
        if data.startswith(sig):
            return name, False
    return None, False


def _jpeg_is_truncated(data: bytes) -> bool:
    """True if the JPEG's last scan is not followed by an end-of-image marker.

    Entropy-coded data can never contain the byte pair FF D9 (a literal FF is
    stuffed as FF 00), so a complete file has an EOI marker after its last
    start-of-scan (FF DA). Searching after the last SOS rather than testing
    only the final two bytes keeps files with a vendor trailer after EOI
    readable, while an EOI belonging to an embedded EXIF thumbnail (which
    sits before the main scan) cannot mask a cut-off main image.
    """
    last_sos = data.rfind(b"\xff\xda")
    if last_sos < 0:
        return True  # no scan at all: the file stops inside the headers
    return data.find(b"\xff\xd9", last_sos + 2) < 0


def _check_depth(img: np.ndarray, path: Path) -> np.ndarray:
    # uint16 stays uint16: 8 bits would keep 16 grey levels of 12-bit camera data.
    if img.dtype in (np.uint8, np.uint16):
        return img
    if img.dtype == np.int8 or img.dtype == np.int16 or img.dtype == np.int32:
        raise ImageReadError(path, f"unsupported format: signed {img.dtype} samples", "unsupported")
    raise ImageReadError(path, f"unsupported format: {img.dtype} (floating-point) samples; "
                               "save the image as 8- or 16-bit", "unsupported")


def read_image(path) -> np.ndarray:
    """Read an image file as RGB (or greyscale), 8 or 16 bits per sample.

    Parameters
    ----------
    path : str or os.PathLike
        Image file. Any path (including non-ASCII) works; the format is
        recognised from the file's content, not its extension.

    Returns
    -------
    numpy.ndarray
        ``H x W x 3`` in **RGB** channel order for colour files, or ``H x W``
        for greyscale files: uint8 for 8-bit files, **uint16 for 16-bit files**
        (as stored, including 10/12/14-bit camera data kept in 16-bit files;
        the pipeline converts them at their own precision). An alpha channel
        is dropped; for multi-frame GIF/TIFF files the first frame is returned.

    Raises
    ------
    ImageReadError
        With a specific ``reason`` and ``kind``: missing file, permission
        denied, a directory, empty file, not an image (unknown signature),
        corrupt image data, truncated JPEG (no end-of-image marker after the
        last scan: libjpeg's "premature end of data" case), or an unsupported
        format (for example WebP, floating-point TIFF, or GIF when the
        installed OpenCV has no GIF decoder).
    """
    p = Path(os.fspath(path))
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ImageReadError(p, "no such file", "missing") from None
    except PermissionError:
        raise ImageReadError(p, "permission denied", "permission") from None
    except IsADirectoryError:
        raise ImageReadError(p, "is a directory, not an image file", "not-a-file") from None
    except OSError as exc:
        raise ImageReadError(p, f"I/O error: {exc.strerror or exc}", "io") from None
    if not data:
        raise ImageReadError(p, "empty file (0 bytes)", "empty")

    fmt, supported = _sniff(data)
    if fmt is None:
        head = data[:8].hex(" ")
        raise ImageReadError(p, f"not an image (unrecognised file signature {head})", "not-an-image")
    if not supported:
        raise ImageReadError(p, f"unsupported format: {fmt}; supported are JPEG, PNG, BMP, GIF, TIFF",
                             "unsupported")
    if fmt == "JPEG" and _jpeg_is_truncated(data):
        raise ImageReadError(
            p, f"truncated JPEG: premature end of data, no end-of-image marker (FF D9) "
               f"after the last scan ({len(data)} bytes)", "truncated")

    buf = np.frombuffer(data, dtype=np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:  # some decoders raise instead of returning None
        img = None
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else "decoder error"
    else:
        detail = None
    if img is None:
        if fmt == "GIF":
            raise ImageReadError(
                p, f"unsupported format: this OpenCV build ({cv2.__version__}) cannot decode GIF "
                   "(or the GIF is corrupt); convert it to PNG", "unsupported")
        why = f" ({detail})" if detail else ""
        raise ImageReadError(p, f"corrupt {fmt} data: the decoder could not read it{why}", "corrupt")

    img = _check_depth(img, p)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    if img.ndim != 3:
        raise ImageReadError(p, f"unsupported format: {img.ndim}-dimensional pixel array", "unsupported")
    channels = img.shape[2]
    if channels == 1:
        return np.ascontiguousarray(img[:, :, 0])
    if channels == 2:  # grey + alpha
        return np.ascontiguousarray(img[:, :, 0])
    if channels == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if channels == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    raise ImageReadError(p, f"unsupported format: {channels} channels", "unsupported")
