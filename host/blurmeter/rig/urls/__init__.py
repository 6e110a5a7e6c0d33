"""pyserial URL handlers of blurmeter (``serial.protocol_handler_packages``).

pyserial looks up ``<package>.protocol_<scheme>`` for ``scheme://`` URLs; importing
:mod:`blurmeter.rig` adds this package to that list, so ``serial.serial_for_url("sim://")`` and
``"simavr://"`` work anywhere pyserial is used.
"""
