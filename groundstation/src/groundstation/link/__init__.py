"""The serial link to the Nano through the XBee USB adapter, split by job:

- ``transport.py``: the pyserial port -- open, read, write, reopen with back-off;
- ``session.py``: pure, bytes in -> messages out -- decoding, TRIGGER de-duplication, sequence
  accounting, the Nano's clock (each message's local time);
- ``commander.py``: a command sent, its ACK/NACK awaited, retried; the outcome is a value;
- ``connection.py``: ``Link``, the reader thread that joins the three and queues the messages.
"""

from .commander import CommandOutcome, Commander
from .connection import Link
from .session import CLOCK_WINDOW_S, TRIGGER_MEMORY, Received, Session
from .transport import LinkStatus, PortLost, SerialTransport, open_serial

__all__ = ["Link", "LinkStatus", "Received", "Session", "Commander", "CommandOutcome", "SerialTransport",
           "PortLost", "open_serial", "CLOCK_WINDOW_S", "TRIGGER_MEMORY"]
