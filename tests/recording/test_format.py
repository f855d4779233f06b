"""twin.recording: the file format, the reader that survives a cut, summaries, the store."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.sessions.format import (
    FORMAT,
    FORMAT_VERSION,
    RecordingError,
    RecordingWriter,
    SessionStore,
    dumps,
    link,
    make_header,
    normalize,
    read,
    scenario_of,
    summary,
)
from twin import __version__
from twin.errors import UnknownName
from twin.scenario import Scenario


def write(path, events, close=True):
    w = RecordingWriter(path, make_header(Scenario(), 7, "test", "rec-1"))
    for e in events:
        w.append(e)
    if close:
        w.close("test")
    return w


EVENTS = [{"type": "reset", "t_s": 0.0, "scenario": "unnamed", "seed": 7, "seq": 1},
          {"type": "motion", "t_s": 0.5, "module": "gripper", "from_mm": [1.0, 2.0, 3.0], "duration_s": 1.25, "seq": 2},
          {"type": "switch", "t_s": 1.0, "sensor": "beam:N", "state": "broken", "seq": 3}]


def test_header_carries_format_versions_scenario_and_seed(tmp_path):
    p = tmp_path / "a.jsonl"
    write(p, EVENTS)
    header = json.loads(p.read_text().splitlines()[0])
    assert header["format"] == FORMAT and header["format_version"] == FORMAT_VERSION
    assert header["twin_version"] == __version__ and header["seed"] == 7 and header["started_at"].endswith("Z")
    assert header["scenario"]["name"] == "test" and header["scenario"]["title"] == "unnamed"
    assert scenario_of(header) == Scenario()  # the whole scenario: it re-creates the same cell


def test_one_json_object_per_line_flushed_as_written(tmp_path):
    p = tmp_path / "a.jsonl"
    w = write(p, [], close=False)
    prev = json.loads(p.read_bytes().split(b"\n")[0])["chain"]
    for k, ev in enumerate(EVENTS, start=2):
        w.append(ev)
        lines = p.read_bytes().split(b"\n")  # another reader sees every line at once
        assert len(lines) == k + 1 and lines[-1] == b""
        line = json.loads(lines[k - 1])
        assert line.pop("chain") == link(prev, ev) and line == ev  # chained to the line before
        prev = link(prev, ev)
    w.close("test")
    rec = read(p)
    assert rec.events == EVENTS and not rec.cut and rec.end["reason"] == "test" and rec.end["events"] == 3


def test_a_kill_mid_line_reads_back_to_the_last_whole_line(tmp_path):
    p = tmp_path / "a.jsonl"
    w = write(p, EVENTS, close=False)
    with open(p, "ab") as f:  # what kill -9 in the middle of a write leaves
        f.write(dumps({"type": "motion", "t_s": 2.0, "module": "sniffer"}).encode()[:17])
    w.close(end=False)
    rec = read(p)
    assert rec.events == EVENTS
    assert rec.truncated and rec.cut and rec.end is None
    s = summary(rec)
    assert s["cut"] and s["truncated"] and not s["ended"] and s["event_count"] == 3 and s["duration_s"] == 1.0


def test_without_its_end_line_a_recording_is_cut_but_not_truncated(tmp_path):
    p = tmp_path / "a.jsonl"
    write(p, EVENTS, close=False).close(end=False)
    rec = read(p)
    assert rec.events == EVENTS and rec.cut and not rec.truncated


def test_a_damaged_line_stops_the_reader_there(tmp_path):
    p = tmp_path / "a.jsonl"
    write(p, EVENTS)
    lines = p.read_text().splitlines()
    lines[2] = lines[2][:10] + "#garbage"
    p.write_text("\n".join(lines) + "\n")
    rec = read(p)
    assert rec.events == EVENTS[:1] and rec.damaged_line == 3 and rec.cut


def _tampered(tmp_path, lines, name="t.jsonl"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return read(p)


def test_every_line_is_chained_and_an_edit_insertion_deletion_or_move_breaks_it_there(tmp_path):
    p = tmp_path / "a.jsonl"
    write(p, EVENTS)
    lines = p.read_text().splitlines()
    rec = read(p)
    assert rec.chained and rec.damaged_line is None and rec.events == EVENTS and "chain" not in rec.header
    edited = json.loads(lines[2])
    edited["state"] = "made"  # an edit that leaves the line valid JSON, its old chain kept
    cases = {"edited": (lines[:2] + [json.dumps(edited)] + lines[3:], 3),
             "deleted": (lines[:2] + lines[3:], 3),
             "inserted": (lines[:3] + [lines[2]] + lines[3:], 4),  # a copy of a line, chain and all
             "moved": (lines[:2] + [lines[3], lines[2]] + lines[4:], 3),
             "header edited": ([lines[0].replace('"seed":7', '"seed":8')] + lines[1:], 1),
             "after the end": (lines + [lines[1]], len(lines) + 1)}
    for what, (tampered, line) in cases.items():
        rec = _tampered(tmp_path, tampered)
        assert rec.damaged_line == line and rec.cut, what
        assert ("chain" in rec.damage or "after the recording's end" in rec.damage), (what, rec.damage)
        assert rec.events == (EVENTS if what == "after the end" else EVENTS[:max(0, line - 2)]), what  # up to it
    no_chain = json.loads(lines[1])
    del no_chain["chain"]
    assert _tampered(tmp_path, [lines[0], json.dumps(no_chain)] + lines[2:]).damage == "it has no chain"


def test_a_line_does_not_follow_in_another_recording(tmp_path):
    """The chain starts from the session's id and start: the same events recorded
    under another id chain differently, so lines cannot be swapped between them."""
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    write(a, EVENTS)
    w = RecordingWriter(b, make_header(Scenario(), 7, "test", "rec-2", started_at=read(a).header["started_at"]))
    for e in EVENTS:
        w.append(e)
    w.close("test")
    la, lb = a.read_text().splitlines(), b.read_text().splitlines()
    assert la[1] != lb[1] and read(b).damaged_line is None
    assert _tampered(tmp_path, la[:1] + lb[1:]).damaged_line == 2
    header = json.loads(la[0])
    header["id"] = "rec-2"  # the header's own chain breaks when its id is changed
    assert _tampered(tmp_path, [json.dumps(header)] + la[1:]).damaged_line == 1


def test_a_format_2_recording_reads_without_a_chain():
    rec = read(__import__("pathlib").Path(__file__).parent / "data" / "estop-v2.jsonl")
    assert rec.header["format_version"] == 2 and not rec.chained and rec.damaged_line is None and not rec.cut
    assert summary(rec)["chained"] is False and summary(rec)["damaged_line"] is None


@pytest.mark.parametrize("content, needle", [
    (b"", "empty"), (b'{"format": "something-else"}\n', "not a workcell recording"),
    (b"not json\n", "not a workcell recording"),
    (json.dumps({"format": FORMAT, "format_version": 99, "scenario": {}, "seed": 1}).encode() + b"\n", "version 99"),
])
def test_what_is_not_a_recording_is_refused_by_name(tmp_path, content, needle):
    p = tmp_path / "x.jsonl"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=needle):
        read(p)
    with pytest.raises(RecordingError, match="no recording"):
        read(tmp_path / "missing.jsonl")


def test_normalize_rounds_floats_and_plain_json():
    assert normalize({"a": np.float64(1 / 3), "b": np.arange(2), "c": float("nan"), "d": (1, True)}) == {
        "a": 0.333333333333, "b": [0, 1], "c": None, "d": [1, True]}
    assert normalize(123456.78901234567) == 123456.789012
    assert json.loads(dumps({"t_s": np.float32(0.1)})) == {"t_s": pytest.approx(0.1, rel=1e-7)}


def test_a_writer_never_overwrites_a_recording(tmp_path):
    p = tmp_path / "a.jsonl"
    write(p, EVENTS)
    with pytest.raises(FileExistsError):
        write(p, EVENTS)


def test_store_lists_finds_and_deletes_by_id(tmp_path):
    store = SessionStore(tmp_path)
    assert store.ids() == []
    write(tmp_path / "20250101-000000.000-aaaaaa.jsonl", EVENTS)
    write(tmp_path / "20250102-000000.000-bbbbbb.jsonl", EVENTS[:1])
    (tmp_path / "notes.txt").write_text("not a recording")
    assert store.ids() == ["20250101-000000.000-aaaaaa", "20250102-000000.000-bbbbbb"]
    assert store.read("20250102-000000.000-bbbbbb").id == "20250102-000000.000-bbbbbb"
    for bad in ("nope", "../etc/passwd", "", "a/b"):
        with pytest.raises(UnknownName, match="unknown session"):
            store.path(bad)
    store.delete("20250101-000000.000-aaaaaa")
    assert store.ids() == ["20250102-000000.000-bbbbbb"]


# ---- format 1 (before grasp events) is still read -------------------------------------------------
V1 = __import__("pathlib").Path(__file__).parent / "data" / "insert-v1.jsonl"


def test_a_format_1_recording_reads_upgraded():
    """A session recorded by the first build (format 1: "beam:M" switches, the
    recorder's `truth` lines, holding told by dwell labels) reads as format 2."""
    from server.sessions.format import read

    rec = read(V1)
    assert rec.header["format_version"] == 1 and not rec.cut
    kinds = {e["type"] for e in rec.events}
    assert "truth" not in kinds and "grasp" in kinds
    beams = [e for e in rec.events if e["type"] == "switch" and e["sensor"] == "beam"]
    assert beams and all(e["beam"] in ("M", "N", "P") for e in beams)
    held = [e["holding"] for e in rec.events if e["type"] == "grasp"]
    assert "pin" in held and "peg" in held


def test_a_format_1_recording_plays_and_exports():
    from server.sessions.export.mcap import to_mcap
    from server.sessions.format import read
    from server.sessions.playstate import Timeline

    tl = Timeline(read(V1))
    end = tl.state_at(tl.duration_s)
    assert end["insertions"] and end["holding"] in ("none", "peg")
    data, info = to_mcap(read(V1))
    assert data[:8] == b"\x89MCAP0\r\n" and info["topics"]["/scene"] > 3


# ---- the sessions index and retention -------------------------------------------------------------
def _many(folder, n):
    from server.sessions.format import RecordingWriter, make_header

    for i in range(n):
        w = RecordingWriter(folder / f"20260101-000000.{i:03d}-aaaaaa.jsonl",
                            make_header(Scenario(), i, "test", f"r{i}"))
        w.append({"type": "reset", "t_s": 0.0, "scenario": "test", "seed": i, "seq": 1})
        w.close("test")


def test_the_index_reads_each_recording_once_across_restarts(tmp_path):
    from server.sessions.format import SessionStore
    from server.sessions.index import SessionIndex

    _many(tmp_path, 40)
    first = SessionIndex(SessionStore(tmp_path))
    listed = first.summaries()
    assert len(listed) == 40 and first.reads == 40 and all(s["event_count"] == 1 for s in listed)
    again = SessionIndex(SessionStore(tmp_path))  # a restarted server: the index on disk
    assert again.summaries() == listed and again.reads == 0
    victim = tmp_path / "20260101-000000.007-aaaaaa.jsonl"
    victim.write_text(victim.read_text() + "")  # same content, new mtime: read again
    with victim.open("a") as f:
        f.write('{"type":"reset","t_s":0.0,"seq":2}\n')
    assert [s["event_count"] for s in again.summaries()][7] == 1 and again.reads == 1  # (after the end line)
    victim.unlink()
    assert len(again.summaries()) == 39


def test_retention_deletes_the_oldest_but_never_the_current(tmp_path):
    import os

    from server.sessions.format import SessionStore
    from server.sessions.index import prune

    _many(tmp_path, 10)
    store = SessionStore(tmp_path)
    size = sum((tmp_path / f"{i}.jsonl").stat().st_size for i in store.ids())
    one = size // 10
    gone = prune(store, max_bytes=4 * one + one // 2, max_age_s=None, keep=store.ids()[0])
    assert store.ids()[0] == "20260101-000000.000-aaaaaa" and len(store.ids()) == 4
    assert gone[0] == "20260101-000000.001-aaaaaa"
    old = tmp_path / f"{store.ids()[1]}.jsonl"
    os.utime(old, (0, 0))
    assert prune(store, None, max_age_s=3600, keep=None) == [old.stem]
