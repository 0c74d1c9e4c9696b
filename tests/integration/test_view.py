"""`lab view` (through `lab up --view`) against a real Foxglove WebSocket protocol client.

The client (bench/foxglove_client.py, over `websockets`) follows the published protocol:
advertise, subscribe, binary message data. What it receives is decoded with mcap_ros2's
deserializer from the advertised schema text alone. Rates are printed, never asserted (the
machine is shared); bench/view_realtime.py measures them (BENCHMARKS.md).
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from mcap_ros2._dynamic import generate_dynamic

from lab.bus import viewer_endpoints
from lab.core import messages as msgs

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from collections.abc import Callable

    from conftest import Children

    from lab.bus import BusConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from foxglove_client import FoxgloveClient

pytestmark = [pytest.mark.integration, pytest.mark.timeout(200)]

LAB = (sys.executable, "-m", "lab")
STARTUP_S = 90.0  # s: generous; daemons may compile numba kernels on a cold cache
EXIT_S = 60.0  # s: a short run's end and its daemons' shutdown


def test_a_foxglove_client_sees_the_rig_live_and_a_stalled_one_holds_nothing_up(
    children: Children, hub: BusConfig, free_port: Callable[[str], int]
) -> None:
    port = free_port("127.0.0.1")
    taken = {hub.listen[0], *viewer_endpoints(hub)}  # free a moment ago: they must differ too
    while any(e.endswith(f":{port}") for e in taken):
        port = free_port("127.0.0.1")
    up = children.run(
        [
            *LAB,
            "up",
            "--mode",
            "realtime",
            "--rig",
            hub.rig,
            "--listen",
            hub.listen[0],
            "--no-record",
            "--duration",
            "6",
            "--view",
            str(port),
            "--json",
        ]
    )
    state_key, events_key = msgs.key(msgs.RigState, hub.rig), msgs.key(msgs.Event, hub.rig)
    with FoxgloveClient(port, STARTUP_S) as client, FoxgloveClient(port, STARTUP_S) as stalled:
        assert client.subprotocol in ("foxglove.websocket.v1", "foxglove.sdk.v1")
        channels = client.wait_advertised({state_key, events_key}, STARTUP_S)
        state = channels[state_key]
        assert (state["schemaEncoding"], state["encoding"]) == ("ros2msg", "cdr")
        assert state["schemaName"] == msgs.schema(msgs.RigState).name
        assert channels[events_key]["schemaEncoding"] == "jsonschema"
        assert channels[events_key]["encoding"] == "json"
        client.subscribe([state, channels[events_key]])
        # a client that subscribes to everything and never reads: the lab must not wait for it
        stalled.subscribe(list(stalled.wait_advertised({state_key}, STARTUP_S).values()))

        received, events, begun = [], [], time.monotonic()
        while (message := client.receive(EXIT_S)) is not None:
            if message.channel["topic"] == state_key:
                received.append(message)
            else:
                events.append(json.loads(message.payload))
            if any(e["kind"] == "finished" and e["daemon"] == "device" for e in events):
                break
        elapsed = time.monotonic() - begun
    summary = json.loads(up.expect('"controller"', EXIT_S))
    assert up.proc.wait(timeout=EXIT_S) == 0, summary.get("faults")
    assert summary["view"] == {"port": port, "exit": 0}
    print(f"rig/state: {len(received)} messages in {elapsed:.1f} s")

    decode = generate_dynamic(state["schemaName"], state["schema"])[state["schemaName"]]
    decoded = [decode(m.payload) for m in received]
    assert len(decoded) > 100, "rig/state barely arrived"
    samples = [d.sample for d in decoded]
    assert all(b > a for a, b in itertools.pairwise(samples)), "samples must increase"
    assert all(math.isfinite(q) for d in decoded for q in d.angle)
    ours = [msgs.decode(msgs.RigState, m.payload) for m in received[:50]]  # payloads untouched
    assert [(o.sample, o.angle) for o in ours] == [(d.sample, tuple(d.angle)) for d in decoded[:50]]
    log_times = [m.log_time_ns for m in received]
    assert log_times == sorted(log_times)
    assert all(  # log time is the receive time: never before the device stamped the sample
        m.log_time_ns >= d.stamp.sec * msgs.NS_PER_S + d.stamp.nanosec
        for m, d in zip(received, decoded)
    )
    assert events and all(set(e["stamp"]) == {"sec", "nsec"} for e in events)


def test_view_on_a_port_in_use_fails_with_one_line(children: Children, hub: BusConfig) -> None:
    first = children.run([*LAB, "view", "--rig", hub.rig, "--port", "0"])
    line = first.expect("lab view: rig", STARTUP_S)
    port = line.rsplit(":", 1)[1]
    second = children.run([*LAB, "view", "--rig", hub.rig, "--port", port])
    assert second.proc.wait(timeout=EXIT_S) == 2
    assert second.proc.stderr is not None
    err = second.proc.stderr.read().strip()
    assert (
        err.startswith(f"lab: cannot serve Foxglove on 127.0.0.1:{port}: ") and "\n" not in err
    ), err
