"""The bus's JSON form of a message schema: name, encoding and text, nothing else."""

from __future__ import annotations

import json

import pytest

from lab.bus.schemas import schema_from_json, schema_json
from lab.core import messages as msgs


@pytest.mark.parametrize("cls", msgs.TYPES, ids=lambda c: c.NAME)
def test_every_schema_round_trips_through_its_wire_form(cls: type[msgs.Message]) -> None:
    schema = msgs.schema(cls)
    body = schema_json(schema)
    assert json.loads(body) == {
        "name": schema.name,
        "encoding": schema.encoding,
        "text": schema.data.decode(),
    }
    assert schema_from_json(body) == schema


@pytest.mark.parametrize(
    ("body", "problem"),
    [
        (b"not json", ValueError),
        (b'{"name": "a", "encoding": "ros2msg"}', KeyError),
        (b"[1, 2]", TypeError),
        (b'{"name": "a", "encoding": "protobuf", "text": ""}', ValueError),
    ],
)
def test_a_malformed_body_raises(body: bytes, problem: type[Exception]) -> None:
    with pytest.raises(problem):
        schema_from_json(body)
