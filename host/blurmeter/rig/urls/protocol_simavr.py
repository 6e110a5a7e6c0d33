"""``simavr://`` for pyserial (see :mod:`blurmeter.rig.simavr`)."""

from ..simavr import SimavrSerial as Serial

__all__ = ["Serial"]
