"""`lab emulate canopen`: the simulated excavator behind two CANopen joint drives, for a bench
without hardware.

Each drive is a ``canopen.LocalNode`` made from the same EDS as the plant's
(``lab.fieldbus.drives``), on the same bus. A drive boots into pre-operational (its boot-up
message, then a heartbeat every ``Producer heartbeat time``); a reset of its communication
(what the plant sends when it configures) puts the simulated rig back at rest at the start of
the trajectory and boots the drive again. While both drives are operational, the rig advances
by T once per SYNC period holding the duties of the last RPDOs (none before the first SYNC),
and each SYNC sends each drive's TPDO with its encoder count: CiA 402's cyclic synchronous
order. The step runs as soon as both drives' RPDOs of the period have come, so that a SYNC
only sends what is ready, as a drive's hardware latches its encoder; a SYNC that finds the
period's RPDOs missing steps first, with the duties held. A drive that leaves the
operational state holds a zero duty.
"""

from __future__ import annotations

import functools
import threading
from typing import Any

import numpy as np

from lab.core import rig
from lab.fieldbus import drives

SYNC_INDEX = 0x1005  # the EDS's COB-ID SYNC
OPERATIONAL = "OPERATIONAL"
NMT_RESET_NODE = 0x81


class Emulator:
    """The drives of ``nodes`` (boom, arm) on ``network`` (``drives.open_network``), the rig
    ``params`` behind them, at rest at ``q0`` (rad) after each reset, stepped ``dt`` s a SYNC."""

    def __init__(
        self,
        network: Any,
        params: rig.RigParams,
        q0: tuple[float, float],
        dt: float,
        eds: str,
        nodes: tuple[int, int],
    ) -> None:
        import canopen

        self._network, self._params, self._q0, self._dt = network, params, q0, dt
        self._lock = threading.Lock()
        self._sim = rig.Rig(params, q0)
        self._sim.step(np.zeros(2), dt)  # the kernels loaded before the first SYNC
        self._sim = rig.Rig(params, q0)
        self._sim.counts()
        self._first = True
        self._stepped = False  # the rig has advanced this SYNC period
        self._fresh = [False, False]  # each drive's RPDO came this SYNC period
        self.syncs = 0  # SYNCs answered, for the log
        self.nodes, self._tpdo, self._rpdo = [], [], []
        for j, node_id in enumerate(nodes):
            node = canopen.LocalNode(node_id, drives.load_od(eds, node_id))
            network.add_node(node)
            tpdo, rpdo = drives.process_data(node)
            node.add_read_callback(functools.partial(self._on_read, j))
            rpdo.add_callback(functools.partial(self._on_duty, j))
            self.nodes.append(node)
            self._tpdo.append(tpdo)
            self._rpdo.append(rpdo)
        sync_id = self.nodes[0].object_dictionary[SYNC_INDEX].default & 0x7FF
        network.subscribe(sync_id, self._on_sync)
        network.subscribe(0, self._on_nmt)  # after each node's own NMT handler
        for node in self.nodes:
            self._boot(node)

    def _boot(self, node: Any) -> None:
        """Boot-up message, then pre-operational with its heartbeat; a zero duty."""
        self._rpdo[self.nodes.index(node)][drives.DUTY].raw = 0
        node.nmt.send_command(NMT_RESET_NODE)  # state 0: sends the boot-up message
        node.nmt.send_command(drives.NMT_PRE_OPERATIONAL)  # starts the heartbeat

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        command, target = data[0], data[1]
        for node in self.nodes:
            if target not in (0, node.id):
                continue
            if command in (NMT_RESET_NODE, drives.NMT_RESET_COMMUNICATION):
                with self._lock:
                    self._sim = rig.Rig(self._params, self._q0)
                self._boot(node)
            elif command == drives.NMT_START:
                with self._lock:
                    self._first, self._stepped = True, False
            elif node.nmt.state != OPERATIONAL:
                with self._lock:
                    self._sim.output_off()

    def _on_read(self, j: int, index: int, subindex: int, od: Any) -> int | None:
        """An SDO read of joint ``j``'s drive: its encoder count now; None for the rest."""
        if od.name != drives.POSITION:
            return None
        with self._lock:
            return int(self._sim.counts()[j])

    def _on_duty(self, j: int, pdo: Any) -> None:
        """Joint ``j``'s RPDO came: with both of the period's, advance the rig now."""
        with self._lock:
            self._fresh[j] = True
            if all(self._fresh) and not (self._first or self._stepped):
                self._step()

    def _step(self) -> None:
        """Advance the rig by T on the duties the RPDOs hold (the lock held)."""
        duty = np.array([r[drives.DUTY].raw / drives.DUTY_FULL for r in self._rpdo])
        self._sim.step(duty, self._dt)
        self._stepped = True

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        if not all(node.nmt.state == OPERATIONAL for node in self.nodes):
            return
        with self._lock:
            if not (self._first or self._stepped):
                self._step()  # the period's RPDOs did not all come: the duties held
            self._first, self._stepped, self._fresh = False, False, [False, False]
            counts = self._sim.counts()
            self.syncs += 1
        for tpdo, c in zip(self._tpdo, counts):
            tpdo[drives.POSITION].raw = int(c)
            tpdo.transmit()

    def close(self) -> None:
        """Stop every drive's heartbeat and leave the bus."""
        for node in self.nodes:
            node.nmt.stop_heartbeat()
        self._network.disconnect()
