"""``sim://`` for pyserial (see :mod:`blurmeter.rig.sim.port`)."""

from ..sim.port import SimSerial as Serial

__all__ = ["Serial"]
