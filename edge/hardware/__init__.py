"""Hardware behind small interfaces: cameras, wheel encoders, IMUs, clocks.

Each kind of device has one interface (:mod:`edge.hardware.base`); real and
mock backends live side by side in this package and configuration picks one,
as gpiozero's pin factories do.  Nothing here touches hardware at import time.
"""
