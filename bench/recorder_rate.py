"""The recorder's sustained rate, against a plain recorder on the same payloads, and its CPU.

This process plays the device: a lab daemon (``device``) whose run has one other daemon, the
recorder (``lab daemon recorder``, spawned with this interpreter). Once both are ready it
publishes the five topics of a lab sample (state, truth, command, telemetry, reference: real
encoded payloads, with the sample index as the attachment, as the daemons send them) at each
rate of a ladder for ``--seconds``, then the device's ``finished`` event, and reads the
recorder's ``recorded`` event: the samples missing per topic. The baseline is the plain
recorder anyone would write: a zenoh callback per sample into the plain ``mcap`` Writer
(``--plain``, also a child process), fed by the same source the same way.

A rate is sustained when no topic misses a sample and the source kept within 5 % of the rate
(the lossless topics block the source when a recorder falls behind). Prints the highest
sustained rate of each and their ratio, and each recorder's CPU share of one core at 1 kHz.

    python bench/recorder_rate.py [--rates 1000,2000,5000,10000,15000,20000,30000]
                                  [--seconds 3] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from harness import ROOT, emit, lab_env, row
from pingpong import free_port

from lab import bus
from lab.core import messages as msgs
from lab.core.fuzzy_pid import FuzzyPid
from lab.runplan import RunOptions
from lab.runtime.daemon import Daemon, Run

TICK = os.sysconf("SC_CLK_TCK")
TELEMETRY = msgs.telemetry_of(FuzzyPid)
FLOWS = {
    msgs.RigState: bus.Flow.LOOP,
    msgs.RigTruth: bus.Flow.TELEMETRY,
    msgs.Command: bus.Flow.LOOP,
    TELEMETRY: bus.Flow.TELEMETRY,
    msgs.Reference: bus.Flow.LOOP,
}
LOSSLESS = (msgs.RigState, msgs.Command, msgs.Reference)
READY_S = 60.0


def payloads() -> dict[type, bytes]:
    """One real payload of each topic (the recorders never decode them)."""
    stamp = msgs.stamp_from_ns(time.time_ns())
    truth = [0.1] * (2 * len(msgs.TRUTH_VALUES))
    terms = msgs.telemetry_values(np.zeros(2), np.full((2, len(FuzzyPid.telemetry)), 0.1))
    return {
        msgs.RigState: msgs.encode(msgs.RigState(stamp, 0, 0.0, (0.1, 0.2), (10, 20))),
        msgs.RigTruth: msgs.encode_values(msgs.RigTruth, stamp, 0, truth),
        msgs.Command: msgs.encode(msgs.Command(stamp, 0, (1.0, -1.0))),
        TELEMETRY: msgs.encode_values(TELEMETRY, stamp, 0, terms),
        msgs.Reference: msgs.encode(msgs.Reference(stamp, 0, (0.1, 0.2), (0.0, 0.0), 0.5, 0.1)),
    }


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def one_rate(rate: float, seconds: float, plain: bool, tmp: Path) -> dict:
    """Record ``rate`` samples/s for ``seconds`` with the lab's recorder or the plain one."""
    port, rig = free_port(), f"bench-rec-{os.getpid()}"
    n = max(int(rate * seconds), 2)
    source = RunOptions(
        "pid", "steps", "realtime", "reduced", None, None, rig, (f"tcp/127.0.0.1:{port}",), ()
    )
    plan = source.plan()
    joined = dataclasses.replace(source, listen=(), connect=(f"tcp/127.0.0.1:{port}",))
    out = tmp / f"{'plain' if plain else 'lab'}-{rate:g}.mcap"
    if plain:
        keys = source.bus(plan.config).credentials  # the device's: the rig's sessions refuse others
        argv = [sys.executable, __file__, "--plain", str(port), rig, str(out), str(n), keys]
    else:
        argv = [sys.executable, "-m", "lab", "daemon", "recorder", *joined.argv()]
        argv += ["--expect", "device,recorder", "--record", str(out)]
    env = lab_env()
    run = Run(plan, source.bus(plan.config), "realtime", ("device", "recorder"))
    recorded: dict = {}
    with Daemon("device", run) as d:
        d.handlers[msgs.EventKind.RECORDED] = lambda e: recorded.update(e.detail)
        pubs = {cls: d.publisher(cls, flow) for cls, flow in FLOWS.items()}
        child = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE)
        try:
            if plain:  # the plain recorder says when it subscribed
                child.stdout.readline()
                for cls in LOSSLESS:
                    pubs[cls].wait_matched(READY_S)
            else:
                d.ready()
            data = [(pubs[cls], p) for cls, p in payloads().items()]
            cpu0, t0 = _cpu_ticks(child.pid), time.monotonic()
            for k in range(n):
                if (pause := t0 + k / rate - time.monotonic()) > 0:
                    time.sleep(pause)
                for pub, payload in data:
                    pub.put(payload, k)
            wall = time.monotonic() - t0
            cpu = (_cpu_ticks(child.pid) - cpu0) / TICK / wall
            if plain:
                recorded = json.loads(child.communicate(timeout=READY_S)[0])
            else:
                d.emit(msgs.EventKind.FINISHED, n - 1)
                while not recorded and child.poll() is None:
                    d.poll_events(0.1)
                child.wait(READY_S)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
            for pub in pubs.values():
                pub.close()
    missing = sum(recorded.get("drops", {}).values()) if recorded else None
    achieved = n / wall
    kept = missing == 0 and achieved >= 0.95 * rate
    return {
        "rate": rate,
        "achieved": achieved,
        "missing": missing,
        "sustained": kept,
        "cpu_share": cpu,
    }


def plain_recorder(port: int, rig: str, path: Path, n: int, keys: str) -> dict:
    """The baseline: a zenoh callback per sample into the plain mcap Writer, until the lossless
    topics reached sample ``n - 1`` (and one second more for the lossy ones)."""
    import zenoh
    from mcap.writer import Writer

    from lab.bus.credentials import load

    rigs = load(keys, rig)
    conf = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
        "transport": {"auth": {"usrpwd": {"user": rigs.user, "password": rigs.password}}},
    }
    last = {msgs.key(c, rig): -1 for c in FLOWS}
    counts = dict.fromkeys(last, 0)
    done = time.monotonic() + 1e9
    with open(path, "wb") as f, zenoh.open(zenoh.Config.from_json5(json.dumps(conf))) as session:
        writer = Writer(f)
        writer.start()
        channels: dict[str, int] = {}

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if key not in channels:
                channels[key] = writer.register_channel(key, "cdr", 0)
            seq = int.from_bytes(sample.attachment.to_bytes(), "little") if sample.attachment else 0
            now = time.time_ns()
            writer.add_message(channels[key], now, sample.payload.to_bytes(), now, seq)
            if key in last:
                last[key], counts[key] = max(last[key], seq), counts[key] + 1

        sub = session.declare_subscriber(f"lab/{rig}/**", on_sample)
        print("subscribed", flush=True)
        loop_keys = [msgs.key(c, rig) for c in LOSSLESS]
        while time.monotonic() < done:
            time.sleep(0.01)
            if done > time.monotonic() + 1 and all(last[k] >= n - 1 for k in loop_keys):
                done = time.monotonic() + 1.0
        sub.undeclare()
        writer.finish()
    return {"drops": {k: n - c for k, c in counts.items()}, "counts": counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--rates", default="1000,2000,5000,10000,15000,20000,30000", help="samples/s, ascending"
    )
    parser.add_argument("--seconds", type=float, default=3.0, help="s of each rate")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plain", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.plain:
        port, rig, path, n, keys = args.plain
        done = plain_recorder(int(port), rig, Path(path), int(n), keys)
        sys.stdout.write(json.dumps(done) + "\n")
        return
    rates = [float(r) for r in args.rates.split(",")]
    results: dict[str, list[dict]] = {"lab": [], "plain": []}
    with tempfile.TemporaryDirectory(prefix="rec-rate-") as tmp:
        for rate in rates:
            for name in results:
                results[name].append(one_rate(rate, args.seconds, name == "plain", Path(tmp)))
    best = {
        n: max((r["rate"] for r in rs if r["sustained"]), default=None) for n, rs in results.items()
    }
    at_1k = {
        n: next((r["cpu_share"] for r in rs if r["rate"] == 1000), None)
        for n, rs in results.items()
    }
    per_sample = len(FLOWS)
    ratio = None if not best["lab"] or not best["plain"] else best["lab"] / best["plain"]
    if args.json:
        fmt = lambda b: "none" if b is None else f"{b * per_sample:.0f} msg/s"  # noqa: E731
        rows = [
            row(
                "recorder: highest rate sustained with 0 gaps",
                fmt(best["lab"]),
                f"plain Writer {fmt(best['plain'])}",
                "n/a" if ratio is None else f"{ratio:.2f}x",
            )
        ]
        if None not in at_1k.values():
            rows.append(
                row(
                    "recorder: CPU at 1 kHz (5 topics), of one core",
                    f"{at_1k['lab']:.2f}",
                    f"plain Writer {at_1k['plain']:.2f}",
                    f"{at_1k['lab'] / at_1k['plain']:.1f}x",
                )
            )
        emit(rows, results=results, best=best)
        return
    print(f"{per_sample} topics per sample, {args.seconds:g} s per rate")
    print(f"{'samples/s':>10} {'recorder':>9} {'achieved':>9} {'missing':>8} {'CPU':>6}")
    for name, rs in results.items():
        for r in rs:
            ok = "" if r["sustained"] else "  not sustained"
            cpu = f"{100 * r['cpu_share']:5.1f}%"
            print(f"{r['rate']:10.0f} {name:>9} {r['achieved']:9.0f} {r['missing']!s:>8} {cpu}{ok}")
    print(f"highest sustained: lab {best['lab']}, plain {best['plain']} samples/s; ratio {ratio}")


if __name__ == "__main__":
    main()
