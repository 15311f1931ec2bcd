"""A simulated XBee-PRO S1 radio in AT command mode on a pty (``groundstation xbee`` tests)."""

from .device import Air, SimXBee
from .model import BAUD_RATES, XBeeModel

__all__ = ["Air", "BAUD_RATES", "SimXBee", "XBeeModel"]
