"""Sessions joining a lab hub at once, as a run's daemons do: how often zenoh hangs or leaves
one unlinked.

Each round opens a hub (``lab.bus.Hub``, on a free loopback port) and starts ``--sessions``
fresh interpreters at once. Each opens its session as a daemon does (``bus.joiner``, the
rig's credentials), declares its token and waits until it sees every other's (a token seen
means a direct link: ``lab.runtime.daemon``). A joiner that has not answered after
``--hang-s`` hung in a zenoh call (killed by PID); one that saw not every token within
``--mesh-s`` was left unlinked. ``lab up`` meets both (``daemon.joining``, its link grace).
Each joiner stays until every one has told; ``--leave`` ends each as soon as it has seen
every token, so that peers leave while others still join (as when ``lab up`` stops a run
whose daemons were not all ready); then only the hung count is a finding (a joiner that saw
a token late, after its joiner left, counts as unlinked).

Prints each count, and the median and max of the open and of the mesh (s).

    python bench/joins.py [--rounds 100] [--sessions 4] [--mesh-s 20] [--hang-s 60] [--leave]
                          [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lab import bus
from lab.bus import BusConfig, TlsConfig
from lab.bus.pingpong import free_port

RIG = "bench"


def _config(port: int, credentials: str) -> BusConfig:
    no_tls = TlsConfig("", "", "")
    return BusConfig(RIG, (f"tcp/127.0.0.1:{port}",), (), credentials, "auto", no_tls, True)


def join(
    port: int, credentials: str, name: str, names: list[str], mesh_s: float, leave: bool
) -> None:
    """One joiner: its open and mesh times and whom it missed, as a JSON line on stdout; its
    token stays until stdin closes (once every joiner has told) unless it may ``leave``."""
    begun = time.monotonic()
    session = bus.open_session(bus.joiner(_config(port, credentials)))
    opened = time.monotonic()
    presence = bus.Presence(session, RIG)
    token = bus.declare_alive(session, RIG, name)
    missing = presence.wait_alive(names, mesh_s)
    meshed = time.monotonic()
    line = {"open_s": opened - begun, "mesh_s": meshed - opened, "missing": sorted(missing)}
    print(json.dumps(line), flush=True)
    if not leave:
        sys.stdin.read()
    token.undeclare()
    os._exit(0)  # the interpreter's teardown of a session adds nothing here


def rounds(count: int, sessions: int, mesh_s: float, hang_s: float, leave: bool) -> dict:
    from lab.runtime.daemon import schemas

    names = [f"d{i}" for i in range(sessions)]
    hung = unlinked = 0
    opens: list[float] = []
    meshes: list[float] = []
    with tempfile.TemporaryDirectory() as home:
        credentials = Path(home) / "credentials"
        credentials.write_text(f"{RIG}:{secrets.token_urlsafe(32)}\n")
        credentials.chmod(0o600)
        for _ in range(count):
            port = free_port()
            with bus.Hub(_config(port, str(credentials)), schemas()):
                argv = [sys.executable, __file__, "--join", str(port), str(credentials)]
                procs = [
                    subprocess.Popen(
                        [*argv, n, ",".join(names), str(mesh_s), "leave" if leave else "stay"],
                        stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE,
                    )
                    for n in names
                ]
                deadline = time.monotonic() + hang_s
                for proc in procs:
                    assert proc.stdout is not None
                    left = max(deadline - time.monotonic(), 0.1)
                    if not select.select([proc.stdout], [], [], left)[0]:
                        hung += 1
                        proc.kill()  # by its PID: a hung zenoh call never returns
                        continue
                    line = json.loads(proc.stdout.readline())
                    opens.append(line["open_s"])
                    meshes.append(line["mesh_s"])
                    unlinked += bool(line["missing"])
                for proc in procs:
                    assert proc.stdin is not None
                    proc.stdin.close()
                for proc in procs:  # a told one may still hang as it leaves
                    try:
                        proc.wait(hang_s)
                    except subprocess.TimeoutExpired:
                        proc.kill()  # by its PID
                        proc.wait()
    return {
        "rounds": count,
        "leave": leave,
        "sessions": sessions,
        "hung": hung,
        "unlinked": unlinked,
        "open_s": {"median": statistics.median(opens), "max": max(opens)} if opens else None,
        "mesh_s": {"median": statistics.median(meshes), "max": max(meshes)} if meshes else None,
    }


def main() -> None:
    if sys.argv[1:2] == ["--join"]:
        port, credentials, name, names, mesh_s, leave = sys.argv[2:8]
        join(int(port), credentials, name, names.split(","), float(mesh_s), leave == "leave")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=100)
    ap.add_argument("--sessions", type=int, default=4)
    ap.add_argument("--mesh-s", type=float, default=20.0)
    ap.add_argument("--hang-s", type=float, default=60.0)
    ap.add_argument("--leave", action="store_true", help="a joiner leaves once it saw all")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    out = rounds(a.rounds, a.sessions, a.mesh_s, a.hang_s, a.leave)
    if a.json:
        print(json.dumps(out))
        return
    joins = out["rounds"] * out["sessions"]
    how = ", each leaving once it saw all" if a.leave else ""
    print(f"{out['rounds']} rounds of {out['sessions']} sessions joining a hub at once{how}:")
    print(f"  hung in a zenoh call: {out['hung']} of {joins} joins")
    if not a.leave:
        print(f"  unlinked after {a.mesh_s:g} s: {out['unlinked']} of {joins} joins")
    for what in ("open_s", "mesh_s"):
        if out[what]:
            figures = out[what]
            print(f"  {what[:-2]}: median {figures['median']:.3f} s, max {figures['max']:.3f} s")


if __name__ == "__main__":
    main()
