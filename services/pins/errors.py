"""Errors of the pins service, in the shared tree (edgetrace.shared.errors):

    MessageError
    └── BadFrame        code "bad_frame"       wrong size or dtype, blank or saturated frame
    EdgetraceError
    └── TooFewPins      code "too_few_pins"    a frame shows fewer pins than the tracker needs
    Conflict
    └── NoFrames        code "no_frames"       a tap ended without a single frame
"""

from __future__ import annotations

from edgetrace.shared.errors import Conflict, EdgetraceError, MessageError


class BadFrame(MessageError):
    code = "bad_frame"


class TooFewPins(EdgetraceError):
    code = "too_few_pins"


class NoFrames(Conflict):
    code = "no_frames"
