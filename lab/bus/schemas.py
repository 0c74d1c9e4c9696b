"""Topic schemas over the bus, so that a viewer can decode without lab's message classes.

Each topic's :class:`lab.core.messages.Schema` is served at ``lab/<rig>/schema/<suffix>``
as one JSON object ``{"name", "encoding", "text"}``; the message encoding is not sent: it
is the one that goes with the schema encoding (ros2msg: cdr, jsonschema: json).
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import zenoh

from lab.core.messages import Schema, rig_key
from lab.errors import BusError

SCHEMA_PREFIX = "schema/"  # lab/<rig>/schema/<topic suffix>: where a topic's schema is served
MESSAGE_ENCODINGS = {"ros2msg": "cdr", "jsonschema": "json"}  # schema encoding: message encoding


def schema_json(schema: Schema) -> bytes:
    """The JSON body that describes ``schema`` on the bus."""
    body = {"name": schema.name, "encoding": schema.encoding, "text": schema.data.decode()}
    return json.dumps(body).encode()


def schema_from_json(body: bytes) -> Schema:
    """The schema a JSON body describes; ValueError, KeyError or TypeError if malformed."""
    obj = json.loads(body)
    encoding = str(obj["encoding"])
    if encoding not in MESSAGE_ENCODINGS:
        raise ValueError(f"unknown schema encoding {encoding!r}")
    return Schema(
        str(obj["name"]), encoding, str(obj["text"]).encode(), MESSAGE_ENCODINGS[encoding]
    )


def serve_schemas(
    session: zenoh.Session, rig: str, schemas: Mapping[str, Schema]
) -> zenoh.Queryable:
    """Answer queries on ``lab/<rig>/schema/**``: one JSON reply per topic suffix asked for.

    Several processes may each serve the schemas of the topics they publish.
    """
    prefix = rig_key(rig, SCHEMA_PREFIX)
    bodies = {prefix + suffix: schema_json(schema) for suffix, schema in schemas.items()}
    keys = {k: zenoh.KeyExpr(k) for k in bodies}
    json_encoding = zenoh.Encoding.APPLICATION_JSON

    def on_query(query: zenoh.Query) -> None:
        with query:
            for k, body in bodies.items():
                if query.key_expr.intersects(keys[k]):
                    query.reply(k, body, encoding=json_encoding)

    return session.declare_queryable(
        prefix + "**", zenoh.handlers.Callback(on_query, indirect=False)
    )


def fetch_schemas(session: zenoh.Session, rig: str, timeout: float) -> dict[str, Schema]:
    """The schemas every process of ``rig`` serves, by topic suffix (e.g. "rig/state").

    Only queryables this session already knows answer: wait for the servers' liveliness.
    """
    prefix = rig_key(rig, SCHEMA_PREFIX)
    replies = session.get(
        prefix + "**",
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
        timeout=timeout,
    )
    found = {}
    for reply in replies:
        sample = reply.result
        if isinstance(sample, zenoh.ReplyError):
            raise BusError(
                f"{prefix}**: error reply: {sample.payload.to_bytes().decode(errors='replace')}"
            )
        where = str(sample.key_expr)
        try:
            found[where.removeprefix(prefix)] = schema_from_json(sample.payload.to_bytes())
        except (ValueError, KeyError, TypeError) as exc:
            raise BusError(f"{where}: malformed schema reply ({exc})") from None
    return found
