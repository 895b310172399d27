"""The one exception tree of edgetrace; library errors are translated into it at the boundary.

    EdgetraceError                 code "error"
    ├── InvalidName                code "invalid_name"      a rig, model or key segment is not allowed
    ├── MessageError               code "bad_message"       a message failed to decode or validate
    ├── ConfigError                code "bad_config"        a setting or environment variable is wrong
    ├── NotFound                   code "not_found"         an unknown model, tap or resource
    ├── Conflict                   code "conflict"          the request does not fit the current state
    ├── SafetyError                code "unsafe"            a motion was refused by a safety limit
    ├── HardwareError              code "hardware"          the arm, camera or simulator failed
    └── BusError                   code "bus"               zenoh itself failed
        ├── RequestTimeout         code "timeout"           no final reply within the timeout
        ├── NoResponder            code "no_responder"      nobody answered (no service, or ACL refused)
        └── RemoteError            code of the peer         the peer replied with a structured error

Every error carries ``code`` (stable, machine-readable), a message, and optionally the ``field``
it concerns. Services reply with those three; clients raise them again as RemoteError.
"""

from __future__ import annotations


class EdgetraceError(Exception):
    """Base of every error edgetrace raises on purpose."""

    code = "error"

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field

    def __str__(self) -> str:
        return f"{self.field}: {self.message}" if self.field else self.message


class InvalidName(EdgetraceError):
    code = "invalid_name"


class MessageError(EdgetraceError):
    code = "bad_message"


class ConfigError(EdgetraceError):
    code = "bad_config"


class NotFound(EdgetraceError):
    code = "not_found"


class Conflict(EdgetraceError):
    code = "conflict"


class SafetyError(EdgetraceError):
    code = "unsafe"


class HardwareError(EdgetraceError):
    code = "hardware"


class BusError(EdgetraceError):
    code = "bus"


class RequestTimeout(BusError):
    code = "timeout"


class NoResponder(BusError):
    code = "no_responder"


class RemoteError(BusError):
    """A peer answered with an error reply; ``code`` is the peer's code."""

    def __init__(self, code: str, message: str, *, field: str | None = None, key: str = "") -> None:
        super().__init__(message, field=field)
        self.code = code
        self.key = key

    def __str__(self) -> str:
        where = f" (from {self.key})" if self.key else ""
        return f"[{self.code}] {super().__str__()}{where}"
