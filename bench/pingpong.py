"""Bare zenoh ping-pong between two processes: the transport baseline of the realtime loop.

Two fresh interpreters (spawned with ``sys.executable``, never forked) are zenoh peers over
tcp/127.0.0.1 (multicast scouting off; the "controller" listens on a free port, the "device"
connects). The device puts a 56-byte ping on one key, paced at ``--rate`` Hz on absolute
deadlines (``t0 + k / rate``; ``--rate 0``: back to back, the lockstep baseline); the
controller answers each ping on another key, and the device records the round trip. Both
publish with CongestionControl.BLOCK and Priority.REAL_TIME and read with a RingChannel and a
blocking ``recv()``: the lab loop's path with none of its work. The lab's state->command
latency is this round trip plus what the lab adds, so its ratio to this one is the lab's cost.

Prints round trips, p50/p99/max (us), the fraction over 0.8 ms, round trips/s and each
process's CPU share of one core over the measured run (its CPU time, all threads).

``--lowlatency`` runs it over zenoh's lowlatency links, as lab's are by default. ``--auth``
measures what authentication costs per sample instead: the sessions as lab opens them
(``lab.bus.session.zenoh_config``, peers, gossip, timestamps), with user/password
authentication and the rig's access policy against the same without both, interleaved
``--repeats`` times, and prints each one's round trip and the ratio of their medians;
``--links`` does the same for lowlatency links against regular ones.

    python bench/pingpong.py [--seconds 5] [--rate 1000] [--loop-cpus 1] [--lowlatency] [--json]
    python bench/pingpong.py --auth|--links [--repeats 3] [--seconds 5] [--loop-cpus 1]

``measure(seconds, rate, loop_cpus)`` (``lab.runtime.latency``, which `lab latency` runs
too) returns the same figures as a dict.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
from pathlib import Path

from lab.bus.pingpong import free_port
from lab.runtime.latency import measure

__all__ = ["cpu_list", "free_port", "measure"]


def compare(
    seconds: float, rate: float, loop_cpus: list[int] | None, repeats: int, what: str
) -> dict:
    """Two kinds of session, interleaved ``repeats`` times: lab's without and with
    authentication (``what`` "auth"), or bare ones over regular and lowlatency links
    ("links"). Each run's figures, the medians, and the second's over the first's."""
    import statistics
    import tempfile

    with tempfile.TemporaryDirectory() as home:
        path = Path(home) / "credentials"
        path.write_text(f"bench:{secrets.token_urlsafe(32)}\n")
        path.chmod(0o600)
        kinds = {
            "auth": {
                "open": {"credentials": str(path)},
                "authenticated": {"credentials": str(path), "auth": True},
            },
            "links": {"regular": {}, "lowlatency": {"lowlatency": True}},
        }[what]
        runs: dict[str, list[dict]] = {name: [] for name in kinds}
        for _ in range(repeats):
            for name, options in kinds.items():
                runs[name].append(measure(seconds, rate, loop_cpus, **options))
    median = {
        name: {k: statistics.median(r[k] for r in rs) for k in ("p50_us", "p99_us")}
        for name, rs in runs.items()
    }
    first, second = median.values()
    ratio = {k: second[k] / first[k] for k in ("p50_us", "p99_us")}
    return {"runs": runs, "median": median, "ratio": ratio}


def cpu_list(text: str | None) -> list[int] | None:
    """``"0,1"`` -> [0, 1]; empty or None -> None (no pinning)."""
    cpus = [int(c) for c in (text or "").split(",") if c.strip()]
    return cpus or None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measured s, after warm-up")
    parser.add_argument("--rate", type=float, default=1000.0, help="pings/s; 0: back to back")
    parser.add_argument("--loop-cpus", default=None, help="pin both processes here, e.g. 1")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--auth", action="store_true", help="authenticated against open, A/B")
    parser.add_argument("--repeats", type=int, default=3, help="--auth, --links: runs of each")
    parser.add_argument("--lowlatency", action="store_true", help="zenoh's lowlatency links")
    parser.add_argument("--links", action="store_true", help="lowlatency against not, A/B")
    args = parser.parse_args()
    cpus = cpu_list(args.loop_cpus)
    if args.auth or args.links:
        what = "auth" if args.auth else "links"
        ab = compare(args.seconds, args.rate, cpus, args.repeats, what)
        if args.json:
            sys.stdout.write(json.dumps(ab) + "\n")
            return
        for name, runs in ab["runs"].items():
            trips = ", ".join(f"{r['p50_us']:.0f}/{r['p99_us']:.0f}" for r in runs)
            print(f"{name:>13}: round trip p50/p99 us {trips}")
        first, second = ab["runs"]
        print(
            f"{second} / {first}, medians: p50 {ab['ratio']['p50_us']:.2f}x, "
            f"p99 {ab['ratio']['p99_us']:.2f}x"
        )
        return
    r = measure(args.seconds, args.rate, cpus, lowlatency=args.lowlatency)
    if args.json:
        sys.stdout.write(json.dumps(r) + "\n")
        return
    pace = f"{args.rate:g} Hz" if args.rate > 0 else "back to back"
    print(
        f"zenoh ping-pong, 56 B, {pace}, {args.seconds:g} s, "
        f"CPUs {cpus or 'not pinned'}: {r['round_trips']} round trips, "
        f"{r['round_trips_per_s']:.0f}/s"
    )
    if r["round_trips"]:
        print(
            f"round trip p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us, "
            f"max {r['max_us']:.0f} us; {100 * r['over_deadline']:.2f} % over 0.8 ms"
        )
    print(
        "CPU share of one core: "
        + ", ".join(
            f"{role} {100 * s:.0f} %" for role, s in r["cpu_share"].items() if s is not None
        )
    )


if __name__ == "__main__":
    main()
