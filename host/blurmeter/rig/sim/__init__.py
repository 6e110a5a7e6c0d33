"""``sim://``: the firmware's own logic (``firmware/lib/bm_core``) under a plant model, as a port.

>>> import serial, blurmeter.rig
>>> port = serial.serial_for_url("sim://?speedup=max&seed=1")   # doctest: +SKIP
>>> port.simulator.shot_truth(1)                                 # doctest: +SKIP
"""

from .board import ShotTruth, SimulatedRig
from .options import SimOptions, parse_sim_url
from .plant import PlantParams
from .port import SimSerial

__all__ = ["ShotTruth", "SimulatedRig", "SimOptions", "SimSerial", "PlantParams", "parse_sim_url"]
