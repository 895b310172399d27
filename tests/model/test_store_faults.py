"""The store under damage: every kind of corrupted file reported and left in place while the rest serve
(edgetrace.services.model.faults, the fast suite of make chaos), old files without a checksum, backups on
import and reset, and writes that fail leaving the old file."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from edgetrace.services.model import faults, store
from edgetrace.services.model.server import ModelServer
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.store import ModelStore, StoreError, unwrap, wrap
from edgetrace.shared.errors import Conflict, MessageError
from edgetrace.shared.messages import Array
from edgetrace.shared.model_messages import AddLineRequest, ImportRequest, SetReferenceRequest
from edgetrace.shared.rig_messages import Empty

from .helpers import POSITIONS, lines, sensor


def _server(folder: Path) -> ModelServer:
    return ModelServer(ModelSettings(store_dir=str(folder)))


@pytest.fixture(scope="module")
def rows() -> dict[str, faults.FaultRow]:
    return {row.kind: row for row in faults.run()}


@pytest.fixture
def good() -> Iterator[tuple[Path, dict[str, bytes]]]:
    with faults.good_store() as (base, baseline):
        yield base, baseline


@pytest.mark.parametrize("kind", sorted(faults.kinds()))
def test_every_kind_of_damage_is_reported_and_left_in_place_while_the_rest_serve(
        kind: str, rows: dict[str, faults.FaultRow]) -> None:
    row = rows[kind]
    assert (row.survived, row.lost) == (True, 0), row.reason
    assert row.reason


def test_the_suite_covers_at_least_the_issues_kinds() -> None:
    kinds = faults.kinds()
    assert len(kinds) >= 17
    for word in ("truncated", "bit flip in the file header", "bit flip in the taxels",
                 "bit flip in the checksum", "negative sigma_n", "huge array shape", "wrong width",
                 "NaN in lines.phi", "inf in taxels",
                 "sigma_n as text", "empty file", "random bytes", "FIFO", "directory", "symlink",
                 "wrong schema version", "another model's file renamed"):
        assert any(word in kind for kind in kinds), word


def test_random_bit_flips_anywhere_are_all_found(good: tuple[Path, dict[str, bytes]]) -> None:
    base, baseline = good
    row = faults._random_flips(base, baseline, flips=25, seed=3)
    assert (row.survived, row.lost) == (True, 0), row.reason
    assert row.reason.startswith("25 of 25")


def test_without_the_checksum_a_bit_flip_loads_silently_and_the_suite_says_so(
        good: tuple[Path, dict[str, bytes]]) -> None:
    """The suite has teeth: a taxel's bit flipped in a bare document (no checksum) changes predictions. The
    flip is of the middle taxel's top mantissa bit: its lowest bit (the checksummed kind's) can round away
    on some CPUs, and a finite value still loads."""
    base, baseline = good

    def bare_flip(folder: Path, name: str, s: faults.Sample) -> str:
        taxels = msgspec.msgpack.decode(s.document)["taxels"]
        data, item = bytes(taxels["data"]), np.dtype(taxels["dtype"]).itemsize
        assert item == 8 and s.document.count(data) == 1
        top = s.document.find(data) + (len(data) // 2) // item * item + 6  # bits 48-55, little-endian
        (folder / f"{name}{store.SUFFIX}").write_bytes(faults._flip(s.document, top, 3))  # bit 51
        return name

    row = faults.trial("bare flip", bare_flip, base, baseline)
    assert not row.survived and row.lost == 1 and row.reason.startswith("loaded as a model")


@pytest.mark.integration
def test_every_kind_at_once_does_not_stop_a_real_model_server() -> None:
    row = faults.served_at_once()
    assert (row.survived, row.lost) == (True, 0), row.reason


def test_table_totals_what_was_tried() -> None:
    text = faults.table([faults.FaultRow("a", True, 0, "why"), faults.FaultRow("b", False, 2, "lost")])
    assert text.splitlines()[-1] == "| **2 tried** | **1** | **2** | |"
    assert "| b | NO | 2 | lost |" in text


def test_a_file_from_a_newer_version_with_an_extra_field_loads_and_answers_the_same(
        good: tuple[Path, dict[str, bytes]]) -> None:
    base, baseline = good
    path = base / "good-a.gplvm"
    doc = msgspec.msgpack.decode(unwrap(path.read_bytes())[0])
    path.write_bytes(wrap(msgspec.msgpack.encode({**doc, "added_in_a_later_release": 1})))
    assert faults.answers(_server(base), "good-a") == baseline["good-a"]  # unknown fields are ignored


def test_a_file_from_before_checksums_loads_with_a_warning_and_its_next_change_adds_one(
        good: tuple[Path, dict[str, bytes]], caplog: pytest.LogCaptureFixture) -> None:
    base, baseline = good
    path = base / "good-a.gplvm"
    path.write_bytes(unwrap(path.read_bytes())[0])
    with caplog.at_level(logging.WARNING, logger="edgetrace.services.model.store"):
        server = _server(base)
    assert "has no checksum" in caplog.text
    assert faults.answers(server, "good-a") == baseline["good-a"]
    assert not unwrap(path.read_bytes())[1]
    line = lines(sensor(seed=5), 1)[0]
    server.add_line("good-a", AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS)))
    document, checksummed = unwrap(path.read_bytes())
    assert checksummed and document == server.export("good-a", Empty()).document


def test_import_never_moves_a_revision_back_unless_asked_and_keeps_the_previous_file(
        good: tuple[Path, dict[str, bytes]]) -> None:
    base, baseline = good
    server = _server(base)
    old_file = (base / "good-a.gplvm").read_bytes()
    older = server.export("good-b", Empty()).document
    assert server.info("good-a", Empty()).revision == 3 and server.info("good-b", Empty()).revision == 2
    with pytest.raises(Conflict, match=r"revision 3 .*revision 2.*good-a\.gplvm\.bak"):
        server.import_("good-a", ImportRequest(document=older))
    assert (base / "good-a.gplvm").read_bytes() == old_file and not (base / "good-a.gplvm.bak").exists()
    assert server.import_("good-a", ImportRequest(document=older, replace=True)).revision == 2
    backup = base / "good-a.gplvm.bak"
    assert backup.read_bytes() == old_file
    restarted = _server(base)
    assert [m.name for m in restarted.list(Empty()).models] == ["good-a", "good-b", "victim"]
    assert restarted.info("good-a", Empty()).revision == 2
    restarted.import_("good-a", ImportRequest(document=backup.read_bytes(), replace=True))
    assert faults.answers(restarted, "good-a") == baseline["good-a"]
    assert faults.answers(_server(base), "good-a") == baseline["good-a"]


def test_import_checks_the_checksum_of_a_store_file(good: tuple[Path, dict[str, bytes]]) -> None:
    base, _ = good
    server = _server(base)
    damaged = faults._in_array("taxels")(faults.sample(base, "victim"))
    with pytest.raises(MessageError, match="checksum mismatch"):
        server.import_("copy", ImportRequest(document=damaged))
    assert not (base / "copy.gplvm").exists()


def test_reset_keeps_the_model_as_its_backup_and_moving_it_back_restores_it(
        good: tuple[Path, dict[str, bytes]]) -> None:
    base, baseline = good
    server = _server(base)
    assert server.reset("good-b", Empty()).removed
    assert not (base / "good-b.gplvm").exists()
    os.replace(base / "good-b.gplvm.bak", base / "good-b.gplvm")
    assert faults.answers(_server(base), "good-b") == baseline["good-b"]


def test_a_file_that_appeared_after_start_up_is_never_overwritten(tmp_path: Path) -> None:
    server = _server(tmp_path)
    late = tmp_path / "late.gplvm"
    late.write_bytes(b"written by someone else")
    tap = Array.of(sensor().tap(0.0))
    with pytest.raises(Conflict, match="appeared after the server started"):
        server.set_reference("late", SetReferenceRequest(taxels=tap))
    assert late.read_bytes() == b"written by someone else"


def test_a_failed_write_keeps_the_old_file_and_revision(good: tuple[Path, dict[str, bytes]],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    base, baseline = good
    server = _server(base)
    before = faults.snapshot(base)

    def no_space(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store.os, "fsync", no_space)
    line = lines(sensor(seed=5), 1)[0]
    with pytest.raises(StoreError, match="No space left"):
        server.add_line("good-a", AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS)))
    monkeypatch.undo()
    assert faults.snapshot(base) == before
    assert faults.answers(server, "good-a") == baseline["good-a"]


def test_a_store_file_is_a_plain_msgpack_map_with_the_documents_sha256() -> None:
    import hashlib

    file = msgspec.msgpack.decode(wrap(b"document bytes"))
    assert file == {"format": "edgetrace-gplvm-file", "version": 1,
                    "sha256": hashlib.sha256(b"document bytes").digest(), "document": b"document bytes"}


def test_reading_refuses_what_is_not_a_regular_file_without_opening_it(tmp_path: Path) -> None:
    fifo = tmp_path / "m.gplvm"
    os.mkfifo(fifo)
    with pytest.raises(StoreError, match="is a FIFO, not a regular file"):
        ModelStore(tmp_path).load("m")
    assert [p.name for p in tmp_path.iterdir()] == ["m.gplvm"]
