"""The shipped Foxglove layout: current, and every message path names a real topic and field."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from lab import config
from lab.core import codec
from lab.core import messages as msgs
from lab.runtime import foxglove_layout

ROOT = Path(__file__).resolve().parents[2]
PATH = re.compile(r'"(?P<topic>[^"]+)"\.(?P<field>\w+)(\[(?P<index>\d+)\])?')
_KEYS = ("value", "xValuePath")  # the keys of a plot series that hold message paths


def _paths(node: Any) -> list[str]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in ([v] if k in _KEYS else _paths(v))]
    if isinstance(node, list):
        return [p for v in node for p in _paths(v)]
    return []


def test_the_shipped_layout_is_the_default_rigs() -> None:
    shipped = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert shipped == foxglove_layout.text(config.load().bus.rig), (
        "regenerate: python -m lab.runtime.foxglove_layout > docs/foxglove-layout.json"
    )


def test_every_message_path_names_a_topic_field_or_a_script_output() -> None:
    rig = "r1"
    body = foxglove_layout.layout(rig, 0.6, 0.3)
    scripts = {
        re.search(r'output = "([^"]+)"', s["sourceCode"]).group(1)  # type: ignore[union-attr]
        for s in body["userNodes"].values()
    }
    paths = _paths(body["configById"])
    assert len(paths) >= 16
    for text in paths:
        m = PATH.fullmatch(text)
        assert m, text
        if m["topic"] in scripts:
            continue
        _, cls = msgs.parse_key(m["topic"])
        fields = {f.name: f for f in dataclasses.fields(cls)}
        assert m["field"] in fields, text
        _, count = codec.split(fields[m["field"]].metadata["ros"])
        assert (m["index"] is None) == (count == 0), text
        assert m["index"] is None or int(m["index"]) < count, text
    log_topic = body["configById"]["Log!events"]["topicToRender"]
    assert log_topic in scripts


def test_the_scripts_read_rig_topics_and_the_events_shape() -> None:
    body = foxglove_layout.layout("r1", 0.6, 0.3)
    for script in body["userNodes"].values():
        inputs = json.loads(re.search(r"inputs = (\[.*\]);", script["sourceCode"]).group(1))  # type: ignore[union-attr]
        assert inputs and all(msgs.parse_key(topic)[0] == "r1" for topic in inputs)
    log = body["userNodes"]["events-log"]["sourceCode"]
    assert "timestamp: e.stamp" in log  # events carry {sec, nsec}: Foxglove's time
    assert json.loads(msgs.encode(msgs.Event.of("d", msgs.EventKind.READY, 0, 5)))["stamp"] == {
        "sec": 0,
        "nsec": 5,
    }
    tip = body["userNodes"]["tip"]["sourceCode"]
    assert "const L1 = 0.6;" in tip and "const L2 = 0.3;" in tip
