"""Exports: MCAP (read back with the mcap reader: topics, schemas, message count)
and viser's scene recording (a .viser file and a self-contained page)."""

from __future__ import annotations

import io
import json

import pytest
import zstandard
from mcap.reader import make_reader

from server.sessions.export.mcap import to_mcap
from server.sessions.export.viser import to_viser
from server.sessions.format import read

from .conftest import GOLDEN, assert_problem
from .test_golden import workcell

SCHEMAS = {"/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms", "/workcell/events": "workcell.Event"}


@pytest.mark.parametrize("name", ["insert", "estop"])
def test_mcap_reads_back_with_topics_schemas_and_count(golden, name):
    rec = read(golden(name))
    data, info = to_mcap(rec, fps=20)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    schemas = {s.id: s for s in summary.schemas.values()}
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == set(SCHEMAS)
    for topic, ch in channels.items():
        s = schemas[ch.schema_id]
        assert s.name == SCHEMAS[topic] and s.encoding == "jsonschema" and ch.message_encoding == "json"
        assert json.loads(s.data)["title"] == SCHEMAS[topic]
    stats = summary.statistics
    assert stats.message_count == info["messages"] == sum(info["topics"].values())
    by_topic = {c.topic: stats.channel_message_counts[c.id] for c in summary.channels.values()}
    assert by_topic == info["topics"]
    assert by_topic["/workcell/events"] == len(rec.events)
    assert by_topic["/tf"] >= 20 * rec.duration_s
    meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["workcell.recording"]["seed"] == str(rec.seed)
    n, last, seen_beam_change = 0, -1, False
    events = []
    for _, channel, msg in reader.iter_messages(log_time_order=False):
        n += 1
        assert msg.log_time >= last  # written in simulated-time order
        last = msg.log_time
        body = json.loads(msg.data)  # valid against its schema: test_foxglove_schemas.py
        if channel.topic == "/workcell/events":
            events.append(body)
            assert msg.log_time == round(body["t_s"] * 1e9)  # log_time from sim time
        elif channel.topic == "/scene" and msg.log_time == 0 and not seen_beam_change:
            ids = {e["id"] for e in body["entities"]}
            assert {"beam/M", "beam/N", "beam/P", "fixture", "gripper", "sniffer", "platen"} <= ids
            seen_beam_change = True
        elif channel.topic == "/tf":
            assert {t["child_frame_id"] for t in body["transforms"]} == {
                "gripper", "sniffer", "gripper/reported", "sniffer/reported"}
    assert n == info["messages"]
    assert sorted(events, key=lambda e: e.get("seq") or 0) == sorted(rec.events, key=lambda e: e.get("seq") or 0)


def test_viser_recording_and_a_self_contained_page(golden):
    rec = read(golden("estop"))
    raw, info = to_viser(rec, fps=5, html=False)
    assert info["frames"] >= 5 * rec.duration_s
    inner_size = int.from_bytes(raw[:8], "little")
    payload = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=inner_size)
    assert len(payload) == inner_size
    page, _ = to_viser(rec, fps=5, html=True)
    text = page.decode()
    assert text.startswith("<!") and "window.__VISER_EMBED_DATA__=" in text
    assert "http://" not in text.split("window.__VISER_EMBED_DATA__")[1][:200]  # the scene is inside the page


def test_a_square_peg_session_records_verifies_and_exports(session):
    """A prism cell (scenarios/square-peg.toml): calibration, a whole insertion (the
    theta axis turns the peg: a `turn` event), recorded; re-executed, it gives every
    event again; it exports to MCAP and to viser's scene recording."""
    from server.sessions.verify import verify
    path = session(("calibrate", {"module": "gripper", "points_per_beam": None}), ("insert", {"hole": 1}),
                   scenario="square-peg", seed=5)
    rec = read(path)
    kinds = {e["type"] for e in rec.events}
    assert {"turn", "insertion", "insertion_result"} <= kinds
    result = next(e for e in rec.events if e["type"] == "insertion_result")
    assert "angle_error_mrad" in result["outcome"]
    assert any(e.get("part_deg") is not None for e in rec.events if e["type"] == "grasp")
    verdict = verify(path)
    assert verdict.ok and verdict.compared >= len(rec.events) // 2, (verdict.diffs, verdict.note)
    data, info = to_mcap(rec, fps=10)
    assert info["topics"]["/workcell/events"] == len(rec.events)
    raw, vinfo = to_viser(rec, fps=5, html=False)
    assert vinfo["frames"] >= 5 * rec.duration_s


# ---- a damaged recording is not exported as if whole ------------------------------------------------------
def _damaged(folder, line: int = 87):
    """The golden insert recording with line `line` made unreadable: the 85 events before it are whole."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = (GOLDEN / "insert.jsonl").read_text().splitlines()
    lines[line - 1] = lines[line - 1][:20] + "#"
    p = folder / "damaged.jsonl"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_export_of_a_damaged_recording_fails_or_with_partial_says_how_much(tmp_path):
    bad, out = _damaged(tmp_path), tmp_path / "s.mcap"
    proc = workcell("export", str(bad), "--format", "mcap", "-o", str(out))
    assert proc.returncode == 1 and proc.stdout == "" and not out.exists(), proc.stdout + proc.stderr
    assert proc.stderr.startswith("workcell: error: damaged: line 87 is damaged (not a JSON event)")
    assert "nothing was written" in proc.stderr and "--partial" in proc.stderr
    proc = workcell("export", str(bad), "--format", "mcap", "-o", str(out), "--partial")
    assert proc.returncode == 3 and out.stat().st_size > 0, proc.stdout + proc.stderr
    assert "line 87 is damaged" in proc.stderr and "wrote the 85 events before it" in proc.stderr
    summary = make_reader(io.BytesIO(out.read_bytes())).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert counts["/workcell/events"] == 85


def test_export_of_an_edited_line_fails_at_its_line(tmp_path):
    """An edit that keeps the line JSON breaks its chain: the export fails there too."""
    lines = (GOLDEN / "estop.jsonl").read_text().splitlines()
    lines[9] = lines[9].replace('"t_s":', '"t_s":1', 1)
    bad = tmp_path / "edited.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    proc = workcell("export", str(bad), "-o", str(tmp_path / "e.mcap"))
    assert proc.returncode == 1 and "line 10 is damaged (its chain does not follow" in proc.stderr, proc.stderr


def test_the_api_refuses_a_damaged_export_unless_partial(app_with, tmp_path):
    data = tmp_path / "data"
    _damaged(data / "recordings")
    with app_with(data_dir=data) as c:
        r = c.get("/api/sessions/damaged/export", params={"format": "mcap"})
        body = assert_problem(r, 409, "recording-damaged")
        assert body["damaged_line"] == 87 and body["events_before"] == 85 and "partial=true" in body["detail"]
        assert r.headers["X-Workcell-Damaged-Line"] == "87"
        r = c.get("/api/sessions/damaged/export", params={"format": "mcap", "partial": "true"})
        assert r.status_code == 200 and r.headers["X-Workcell-Damaged-Line"] == "87"
        assert r.headers["X-Workcell-Export"].startswith("partial=True, events=85")
        summary = make_reader(io.BytesIO(r.content)).get_summary()
        assert sum(summary.statistics.channel_message_counts.values()) > 85
        whole = c.get("/api/sessions/damaged/events")
        assert whole.headers["X-Workcell-Damaged-Line"] == "87" and len(whole.text.splitlines()) == 86
        listed = {x["id"]: x for x in c.get("/api/sessions").json()["sessions"]}["damaged"]
        assert listed["damaged_line"] == 87 and listed["cut"] and listed["chained"]
