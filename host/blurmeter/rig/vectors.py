"""Reader of the shared protocol test vectors (``tests/vectors/protocol.txt``).

The format is specified in ``docs/protocol.md`` §14; the firmware's GoogleTest
suite has its own C++ reader, and every Python consumer (the host protocol
tests, the simavr end-to-end replay) uses this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["VectorStep", "decode_escapes", "load_vectors"]


@dataclass
class VectorStep:
    """One request of a vector block and the replies it must produce.

    ``expects`` holds ``(kind, text)`` pairs, ``kind`` being ``"exact"`` (the
    reply line as it is) or ``"regex"`` (a Python regex the whole line matches).
    """

    request: bytes
    line_no: int
    expects: list[tuple[str, str]] = field(default_factory=list)

    @property
    def text(self) -> str | None:
        """The request as one line, when it is exactly one printable line plus its newline."""
        if not self.request.endswith(b"\n") or self.request.count(b"\n") != 1:
            return None
        body = self.request[:-1]
        if any(not 0x20 <= b <= 0x7E for b in body):
            return None
        return body.decode("ascii")


def decode_escapes(text: str) -> bytes:
    r"""Bytes of a ``>e`` request: ``\\``, ``\n``, ``\r``, ``\t`` and ``\xHH`` escapes."""
    out = bytearray()
    i = 0
    while i < len(text):
        c = text[i]
        if c != "\\":
            out += c.encode("latin-1")
            i += 1
            continue
        nxt = text[i + 1]
        if nxt == "x":
            out.append(int(text[i + 2:i + 4], 16))
            i += 4
            continue
        out += {"\\": b"\\", "n": b"\n", "r": b"\r", "t": b"\t"}[nxt]
        i += 2
    return bytes(out)


def load_vectors(path: Path) -> list[list[VectorStep]]:
    """Blocks of steps; each block starts from a freshly booted rig.

    Raises
    ------
    ValueError
        On a line that is none of the documented kinds (with its line number).
    """
    blocks: list[list[VectorStep]] = []
    current: list[VectorStep] | None = None
    for n, raw in enumerate(Path(path).read_text(encoding="ascii").split("\n"), start=1):
        line = raw.rstrip("\r")
        if not line:
            current = None
            continue
        if line.startswith("#"):
            continue
        if current is None:
            current = []
            blocks.append(current)
        if line.startswith(">e "):
            current.append(VectorStep(decode_escapes(line[3:]), n))
        elif line.startswith("> "):
            current.append(VectorStep(line[2:].encode("ascii") + b"\n", n))
        elif line.startswith("<~ ") and current:
            current[-1].expects.append(("regex", line[3:]))
        elif line.startswith("< ") and current:
            current[-1].expects.append(("exact", line[2:]))
        else:
            raise ValueError(f"{path}:{n}: unrecognised vector line {line!r}")
    return blocks
