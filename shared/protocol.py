"""The wire protocol described once, as data: every key expression, who serves it, its request and reply
types, its side effects and its errors. docs/protocol.md's tables and docs/schema/*.json are generated
from this description (shared/schema.py), and tests check it covers every builder of shared/keys.py.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from edgetrace.shared import keys
from edgetrace.shared.bench_messages import TaxelsEcho
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.messages import ErrorReply, Message
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ExportReply,
    ImportRequest,
    LabelLineRequest,
    LabelsReply,
    LineReply,
    ModelDocument,
    ModelInfo,
    ModelList,
    PredictBatchRequest,
    PredictionBatchReply,
    PredictionReply,
    PredictRequest,
    ResetReply,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import (
    ClearRequest,
    Empty,
    Frame,
    LeaseReply,
    LeaseRequest,
    MoveRequest,
    NeutralReply,
    PoseReply,
    ReleaseRequest,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    Truth,
    UnwindRequest,
)
from edgetrace.shared.run_events import RunEvent
from edgetrace.shared.sim_messages import SetStimulus

Kind = Literal["queryable", "publication", "liveliness"]

ARM = "sim (`python -m edgetrace.sim`) or ABB bridge (`python -m edgetrace.services.arm`)"
MODEL = "model server (`python -m edgetrace.services.model`)"
PINS = "pins (`python -m edgetrace.services.pins`)"
SIM = "sim (`python -m edgetrace.sim`)"
COORDINATOR = "coordinator (`python -m edgetrace.services.coordinator`)"
MODEL_KEY = ("invalid_name", "the name segment is not a valid name, or is a wildcard")
MODEL_NAME = ("not_found", "no model of that name (set_reference or import creates one)")
MODEL_FILE = ("conflict", "the model's store file failed to load at start (the message names the file)")


@dataclass(frozen=True)
class Endpoint:
    """One key expression of the protocol.

    ``builder`` is the edgetrace.shared.keys function that builds it and ``fixed`` its arguments that are
    constant here (an operation); the others are the key's variable segments. ``reply`` is what a publication
    carries. ``keyed`` says what the server reads from the query's key ("model", "tap"): the key must
    name exactly one, so a wildcard there is refused. ``errors`` are (code, when) beyond a malformed request.
    """

    builder: Callable[..., str]
    kind: Kind
    server: str
    summary: str
    request: type[Message] | None = None
    reply: type[Message] | None = None
    side_effect: str = ""
    fixed: dict[str, str] = field(default_factory=dict)
    keyed: str = ""
    errors: tuple[tuple[str, str], ...] = ()

    def variables(self) -> list[str]:
        """The builder's parameters that are segments of the key (not fixed here)."""
        return [p for p in inspect.signature(self.builder).parameters if p not in self.fixed]

    def pattern(self) -> str:
        """The key with ``{name}`` for each variable segment, built by the real builder."""
        samples = {p: _sample(i) for i, p in enumerate(self.variables())}
        key = self.builder(**self.fixed, **samples)
        for name, sample in samples.items():
            key = key.replace(str(sample), "{" + name + "}")
        return key


def _sample(index: int) -> str:
    """A value no key contains otherwise, valid both as a name and as a tap id."""
    return str(987654320 + index)


def _arm(op: keys.ArmOp, request: type[Message], side_effect: str, summary: str,
         errors: tuple[tuple[str, str], ...], reply: type[Message] = PoseReply) -> Endpoint:
    return Endpoint(keys.arm, "queryable", ARM, summary, request, reply, side_effect, {"op": op.value},
                    errors=errors)


def _model(op: keys.ModelOp, request: type[Message], reply: type[Message], summary: str,
           side_effect: str = "", errors: tuple[tuple[str, str], ...] = ()) -> Endpoint:
    needs_model = op not in (keys.ModelOp.SET_REFERENCE, keys.ModelOp.IMPORT, keys.ModelOp.RESET)
    known = (MODEL_NAME,) if needs_model else ()
    return Endpoint(keys.model, "queryable", MODEL, summary, request, reply, side_effect, {"op": op.value},
                    keyed="model", errors=(MODEL_KEY, *known, MODEL_FILE, *errors))


_UNSAFE = ("unsafe", "the pose is outside the rig's safety limits, or a stop is in force (field `stopped`)")
_HARDWARE = ("hardware", "the controller or simulator failed (the message says how)")
_LEASED = ("conflict", "the rig is leased to another run: the request lacks its `lease_id` (the message "
           "names the holder)")

ENDPOINTS: tuple[Endpoint, ...] = (
    _arm(keys.ArmOp.MOVE, MoveRequest, "moves the arm", "move the sensor to a pose above the work surface",
         (_UNSAFE, _HARDWARE, _LEASED)),
    _arm(keys.ArmOp.TAP, TapRequest, "moves the arm down and back; publishes tap events (and frames)",
         "tap: move above the pose, press to the depth, retract; the reply gives the tap's id",
         (_UNSAFE, _HARDWARE, _LEASED), reply=TapReply),
    _arm(keys.ArmOp.UNWIND, UnwindRequest, "lifts the sensor and turns it back by whole turns",
         "unwind the sensor's cable: θ += 2π·turns, in legs within the per-move limit, clear of the object",
         (_UNSAFE, _HARDWARE, _LEASED)),
    _arm(keys.ArmOp.POSE, Empty, "", "the pose the arm holds", (_HARDWARE,)),
    _arm(keys.ArmOp.STOP, StopRequest, "latches a stop: every later motion is refused until clear",
         "stop the arm now (from anyone, leased or not)",
         (("hardware", "the stop is in force but the pose is not known yet"),)),
    _arm(keys.ArmOp.CLEAR, ClearRequest, "clears the stop latch and a latched hardware fault",
         "allow motion again after a stop or a fault", (_HARDWARE, _LEASED)),
    _arm(keys.ArmOp.LEASE, LeaseRequest, "leases the rig to one run until released or its holder's "
         "liveliness token goes", "take the rig's lease: one run drives the rig at a time",
         (("conflict", "another run holds the lease (the message names it)"),
          ("not_found", "the holder's liveliness token `alive_key` is not on the bus")), reply=LeaseReply),
    _arm(keys.ArmOp.RELEASE, ReleaseRequest, "frees the rig's lease", "give the rig's lease back",
         (("conflict", "the lease is another run's"), ("not_found", "no lease is held")), reply=LeaseReply),
    Endpoint(keys.tap_events, "publication", ARM, "a tap's start, end or failure (lossless)",
             reply=TapEvent),
    Endpoint(keys.frames, "publication", f"{SIM}, or {PINS} reading its own camera with "
             "EDGETRACE_PINS_PUBLISH_FRAMES=1", "every camera frame of a tap, between its start and end "
             "events (lossless; a real rig's camera is read by the pins service directly, which republishes "
             "its frames only when told to)", reply=Frame),
    Endpoint(keys.tap_taxels, "queryable", PINS, "the taxels of one tap, waiting (at most `timeout_s`) "
             "until the tap is complete", TaxelsRequest, TapTaxels, keyed="tap", errors=(
                 ("invalid_name", "the last segment is not a non-negative integer"),
                 ("not_found", "the tap is no longer kept (the pins service keeps the last `keep_taps`)"),
                 ("timeout", "the tap did not complete within `timeout_s` (or was never seen)"),
                 ("conflict", "the tap could not be extracted (no neutral, no frame 0)"),
                 ("no_frames", "the tap ended without a single frame"),
                 ("bad_frame", "a frame of the tap had the wrong size or dtype, or was blank"),
                 ("too_few_pins", "a frame of the tap showed too few pins to track"))),
    Endpoint(keys.neutral, "queryable", PINS, "recapture the neutral (no-contact) frame", Empty,
             NeutralReply, "replaces the neutral frame every later tap is measured against", errors=(
                 ("not_found", "no frame seen yet: the next tap's frame 0 becomes the neutral"),
                 ("too_few_pins", "the frame shows too few pins"))),
    Endpoint(keys.sim_truth, "queryable", SIM, "the stimulus outline, for scoring only", Empty, Truth),
    Endpoint(keys.sim_stimulus, "queryable", SIM, "load a stimulus (and reseed the sim)", SetStimulus, Truth,
             "replaces the simulated world and restarts its random draws", errors=(
                 ("bad_config", "not a built-in name, a valid JSON stimulus, or 'none'"),)),
    Endpoint(keys.coordinator, "queryable", COORDINATOR, "trace one contour; replies when the run ends "
             "(seconds to minutes: use a long query timeout), with the record's files if asked "
             "(`return_files`)", RunRequest, RunReply,
             "drives the arm, trains the model it names (reset first only with `fresh`), writes a run "
             "record under the service's results root",
             {"op": keys.CoordinatorOp.RUN.value}, errors=(
                 ("conflict", "a run is already going on this rig, or the model exists and `fresh` is false "
                  "(field `model`); both refused before the first tap"),
                 ("bad_config", "a settings field is wrong, `out_dir` leads outside the results root or "
                  "cannot be written (field `out_dir`), or a stimulus was named on a rig with no sim"),
                 ("hardware", "the arm or sim failed (any error of a service the run drives ends the "
                  "run and is replied with that service's code)"))),
    Endpoint(keys.coordinator, "queryable", COORDINATOR, "whether a run is going, and its last step",
             Empty, RunStatus, fixed={"op": keys.CoordinatorOp.STATUS.value}),
    Endpoint(keys.coordinator, "publication", COORDINATOR, "one per step of a run, and one at its end",
             reply=RunProgress, fixed={"op": keys.CoordinatorOp.PROGRESS.value}),
    Endpoint(keys.coordinator, "publication", "whoever runs the policy: the coordinator service or "
             "`edgetrace run`", "every entry of a run's record as it is made (start with the settings and "
             "outline, taps, predictions, lines, edges, phase changes, end with the metrics; lossless) — "
             "what `edgetrace view` draws and records", reply=RunEvent,
             fixed={"op": keys.CoordinatorOp.EVENTS.value}),
    _model(keys.ModelOp.SET_REFERENCE, SetReferenceRequest, ModelInfo,
           "create a model from its reference tap (r = 0, φ = 0)", "creates the model and its store file",
           (("conflict", "the model exists (reset it first)"),)),
    _model(keys.ModelOp.ADD_LINE, AddLineRequest, LineReply,
           "label a line of taps by dissimilarity and add it if it brackets the edge",
           "adds the line, refits, writes the store file (revision + 1)",
           (("conflict", "the model has no reference tap"),
            ("bad_message", "positions not strictly increasing, or fewer than 2 taps"),
            ("numerical", "the covariance stayed singular (the model is unchanged)"),
            ("store", "the store file could not be written (the model is unchanged)"))),
    _model(keys.ModelOp.LABEL_LINE, LabelLineRequest, LabelsReply,
           "how add_line would label a line (edge, bracketed, r labels, predicted r near the edge), the "
           "model unchanged"),
    _model(keys.ModelOp.PREDICT, PredictRequest, PredictionReply, "(r, φ) of one tap, with r's uncertainty",
           errors=(("conflict", "the model has no line yet (a reference alone cannot predict)"),)),
    _model(keys.ModelOp.PREDICT_BATCH, PredictBatchRequest, PredictionBatchReply,
           "predict k taps at once: one array per quantity, row i for tap i",
           errors=(("conflict", "the model has no line yet"),)),
    _model(keys.ModelOp.INFO, Empty, ModelInfo, "size, hyperparameters, revision and lines of a model"),
    _model(keys.ModelOp.EXPORT, Empty, ExportReply, "the whole model as one ModelDocument "
           "(msgpack bytes inside the msgpack reply)"),
    _model(keys.ModelOp.IMPORT, ImportRequest, ModelInfo, "load a ModelDocument under this name",
           "creates or (with replace) overwrites the model and its store file",
           (("conflict", "the model exists and replace is false"),
            ("bad_message", "the document is not a valid ModelDocument"),
            ("store", "the store file could not be written"))),
    _model(keys.ModelOp.RESET, Empty, ResetReply, "delete a model (removed = whether there was one)",
           "deletes the model and its store file"),
    Endpoint(keys.models_list, "queryable", MODEL, "every model the server holds, and store files it could "
             "not load", Empty, ModelList),
    Endpoint(keys.bench, "queryable", "`edgetrace bench` (`python -m edgetrace.services.bench_bus`, only "
             "while the bench runs)", "echo 254 taxels back negated (bus round-trip benchmark)", TaxelsEcho,
             TaxelsEcho,
             fixed={"name": "echo"}),
    Endpoint(keys.alive, "liveliness", "every service, under its rig and service name", "liveliness token: "
             "present while the process runs. rig: the rig a rig service serves or drives (sim, arm, pins, "
             "coordinator, run: `edgetrace run`), `-` for the rig-less ones (router, model, bench-echo, "
             "tools); instance: host-pid unless EDGETRACE_INSTANCE is set. `edgetrace/@v1/@alive/a/**` is "
             "rig a's services; `edgetrace status` lists them all"),
)

SELECTORS: dict[Callable[[], str], str] = {
    keys.alive_all: "every liveliness token (`session.liveliness().get` or a liveliness subscriber)",
}

# Messages that travel inside others or in files rather than as a key's request or reply.
CARRIED: tuple[type[Message], ...] = (ErrorReply, ModelDocument)


def message_types() -> list[type[Message]]:
    """Every top-level message of the protocol, in document order, each once."""
    found: list[type[Message]] = []
    for endpoint in ENDPOINTS:
        for kind in (endpoint.request, endpoint.reply):
            if kind is not None and kind not in found:
                found.append(kind)
    return found + [k for k in CARRIED if k not in found]
