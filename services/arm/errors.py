"""Errors of the ABB bridge, all under edgetrace.shared.errors.HardwareError (code "hardware") so remote
clients handle them alike; socket errors are translated into these at the client boundary.

    HardwareError (shared)
    ├── ControllerUnreachable   no TCP connection to the controller could be made
    ├── ConnectionLost          the socket dropped mid-request: the request's effect is unknown
    │   └── ReplyTimeout        no complete reply in time (the socket is closed: a late reply is never read)
    ├── ControllerRefused       the controller acknowledged with 0 (unknown command, unreachable pose)
    └── ProtocolError           a frame of the wrong size or with values the protocol cannot carry
"""

from __future__ import annotations

from edgetrace.shared.errors import HardwareError


class ControllerUnreachable(HardwareError):
    """No TCP connection to the controller could be made."""


class ConnectionLost(HardwareError):
    """The socket dropped mid-request; whether the controller acted on it is unknown."""


class ReplyTimeout(ConnectionLost):
    """No complete reply within the timeout; the socket was closed so a late reply cannot be misread."""


class ControllerRefused(HardwareError):
    """The controller replied with ack 0."""


class ProtocolError(HardwareError):
    """A frame that does not follow the protocol (wrong size, non-finite or out-of-range value)."""
