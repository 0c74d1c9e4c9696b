"""`lab view` under a realtime run: what a Foxglove client receives, and what it costs the loop.

Runs ``lab up --controller fpid`` (the circle, realtime, no recorder, its own rig name and
loopback ports) twice: alone (the baseline), then with ``--view PORT`` and one Foxglove
client (bench/foxglove_client.py, off the loop pair's CPU) subscribed to every channel and
reading everything. Prints the late and missing commands of each run and their ratio (with
view / alone), and the messages a second the client received: rig/state alone and all
channels, over the span from its first to its last rig/state message.

    python bench/view_realtime.py [--duration 15] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from typing import Any

from foxglove_client import FoxgloveClient
from harness import emit, lab_env, row
from pingpong import free_port

STARTUP_S = 120.0  # s: a cold numba cache compiles for tens of seconds


def lab_up(duration: float, view_port: int | None) -> subprocess.Popen[str]:
    rig = f"bench{free_port()}"
    argv = [sys.executable, "-m", "lab", "up", "--mode", "realtime", "--no-record", "--json"]
    argv += ["--duration", repr(duration), "--rig", rig]
    listen = free_port()
    while listen == view_port:  # both were free a moment ago: they must differ too
        listen = free_port()
    argv += ["--listen", f"tcp/127.0.0.1:{listen}"]
    if view_port is not None:
        argv += ["--view", str(view_port)]
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=lab_env()
    )


def _finish(up: subprocess.Popen[str]) -> dict[str, Any]:
    out, _ = up.communicate(timeout=STARTUP_S + 120)
    if up.returncode != 0:
        raise SystemExit(f"lab up exited with {up.returncode}: {out[-400:]}")
    return json.loads(out)


def _watch(port: int, seen: dict[str, list[int]], done: threading.Event) -> None:
    """Subscribe to every channel as it appears; note each message's arrival (monotonic ns).

    Runs off the loop pair's CPU, as every process of a run but the pair does (the threads
    the client starts inherit it).
    """
    cpus = os.sched_getaffinity(0)
    if len(cpus) > 1:
        os.sched_setaffinity(threading.get_native_id(), cpus - {max(cpus)})
    with FoxgloveClient(port, STARTUP_S) as client:
        subscribed: set[int] = set()
        while True:
            fresh = [c for i, c in client.channels.items() if i not in subscribed]
            if fresh:
                client.subscribe(fresh)
                subscribed |= {c["id"] for c in fresh}
            message = client.receive(0.1)
            if message is not None:
                seen.setdefault(message.channel["topic"], []).append(time.monotonic_ns())
            elif done.is_set():
                return


def run(duration: float) -> dict[str, Any]:
    alone = _finish(lab_up(duration, None))
    port = free_port()
    seen: dict[str, list[int]] = {}
    done = threading.Event()
    up = lab_up(duration, port)
    watcher = threading.Thread(target=_watch, args=(port, seen, done), daemon=True)
    watcher.start()
    viewed = _finish(up)
    done.set()
    watcher.join(timeout=30)
    state = next((t for t in seen if t.endswith("/rig/state")), None)
    arrivals = seen.get(state, []) if state else []
    span_s = (arrivals[-1] - arrivals[0]) / 1e9 if len(arrivals) > 1 else 0.0
    first, last = (arrivals[0], arrivals[-1]) if arrivals else (0, 0)
    total = sum(sum(first <= t <= last for t in ts) for ts in seen.values())
    loops = {"alone": alone["loop"], "view": viewed["loop"]}
    return {
        "duration_s": duration,
        "late_commands": {k: v["late_commands"] for k, v in loops.items()},
        "missing_commands": {k: v["missing_commands"] for k, v in loops.items()},
        "late_ratio": loops["view"]["late_commands"] / max(loops["alone"]["late_commands"], 1),
        "latency_p99_us": {k: v["latency_p99_us"] for k, v in loops.items()},
        "client": {
            "channels": len(seen),
            "state_messages": len(arrivals),
            "state_per_s": (len(arrivals) - 1) / span_s if span_s else None,
            "all_per_s": total / span_s if span_s else None,
        },
    }


def rows(out: dict[str, Any]) -> list[dict[str, str]]:
    """The figures beside their baseline: late commands with the view against alone, and what
    the client received (no baseline)."""
    late, client = out["late_commands"], out["client"]
    state, every = client["state_per_s"] or 0.0, client["all_per_s"] or 0.0
    return [
        row(
            "late commands, lab view + a Foxglove client",
            str(late["view"]),
            f"{late['alone']} alone",
            f"{out['late_ratio']:.2f}x",
        ),
        row(
            "Foxglove client: rig/state, all channels",
            f"{state:.0f} /s, {every:.0f} /s over {client['channels']}",
            "",
            "",
        ),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=15.0, help="run length, s")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    out = run(args.duration)
    if args.json:
        emit(rows(out), **out)
        return
    late, missing, client = out["late_commands"], out["missing_commands"], out["client"]
    print(f"{args.duration:g} s realtime runs (fpid, circle, no recorder)")
    print(
        f"late commands: alone {late['alone']}, with view + client {late['view']} "
        f"(x{out['late_ratio']:.2f}); missing {missing['alone']} / {missing['view']}"
    )
    print(
        f"client: {client['state_messages']} rig/state messages, "
        f"{client['state_per_s'] or 0:.0f} /s rig/state, {client['all_per_s'] or 0:.0f} /s over "
        f"{client['channels']} channels"
    )


if __name__ == "__main__":
    main()
