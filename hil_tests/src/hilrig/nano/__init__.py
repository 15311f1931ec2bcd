"""The simulated Arduino Nano: the real firmware.elf on simavr with a LIDAR-Lite v3 model (simnano).

``SimNano`` starts ``hil_tests/build/simnano``, feeds it (a profile, distances, faults, link
impairments), follows its simulated time and stops it cleanly; ``Profile`` writes profile files.
How the rig works, the profile format and the commands: docs/hil.md.
"""

from .flight import Flight
from .keys import RIG_KEY, eeprom_image, provision
from .profile import Profile
from .sim import SIMNANO, FIRMWARE_ELF, SimEvent, SimNano, SimNanoError, build

__all__ = ["RIG_KEY", "eeprom_image", "provision", "Flight", "Profile", "SimNano", "SimNanoError", "SimEvent", "SIMNANO", "FIRMWARE_ELF", "build"]
