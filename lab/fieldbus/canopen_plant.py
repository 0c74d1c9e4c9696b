"""The CANopen plant: a real rig's two joint drives over python-can, found by name (``canopen``).

Each joint is a drive node (``lab.fieldbus.drives``), its id and the EDS in ``[plants.canopen]``.
The lifecycle is the drives' NMT: ``configure`` opens the bus, resets each drive's
communication and waits for its boot-up (pre-operational); ``activate`` writes a zero duty and
starts the drives (operational); ``deactivate`` writes a zero duty and returns them to
pre-operational; ``cleanup`` stops them and closes the bus. Each sample ``read`` sends SYNC and
waits up to ``pdo_wait`` of the sample time for each drive's TPDO (its encoder count; a drive
that has not answered keeps its last count); a drive silent for ``silent_syncs`` SYNCs in a
row, or whose heartbeat says it left the operational state, is a PlantFault. ``write`` sends
each drive's RPDO, which it applies at the next SYNC. On a real rig python-can's interface is
``socketcan`` and the channel the CAN port (``can0``); the default is the emulator's bus
(``lab emulate canopen``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from lab.core.control import Parameter, Value
from lab.core.plant import Plant, PlantFault
from lab.fieldbus import drives

HEARTBEAT_GRACE_S = 0.5  # after start, how long a drive's heartbeat may still say pre-operational


class CanopenPlant(Plant):
    """Two CANopen joint drives: SYNC, encoder counts by TPDO, PWM duty by RPDO (CiA 301)."""

    name = "canopen"
    parameters = (
        Parameter("eds", "", "", doc="the drives' EDS or DCF file; empty: lab's drive.eds"),
        Parameter("boom_node", "", 1, (1, 127), doc="the boom drive's node id"),
        Parameter("arm_node", "", 2, (1, 127), doc="the arm drive's node id"),
        Parameter("interface", "", drives.UDP_MULTICAST, doc="python-can interface (socketcan)"),
        Parameter("channel", "", drives.DEFAULT_CHANNEL, doc="python-can channel (can0)"),
        Parameter("silent_syncs", "", 50, (1, 10000), doc="SYNCs a drive may miss in a row"),
        Parameter("pdo_wait", "", 0.4, (0.01, 0.9), doc="share of T read() waits for TPDOs"),
    )

    @classmethod
    def check(cls, params: Mapping[str, Value]) -> None:
        drives.check(str(params["eds"]), (int(params["boom_node"]), int(params["arm_node"])))

    def configure(self, q0: tuple[float, float], dt: float) -> None:
        p = self.params
        self._wait_s = float(p["pdo_wait"]) * dt
        self._rad_per_count = self.rig.encoder.rad_per_count
        self._counts = np.zeros(2, dtype=np.int64)
        self._silent = [0, 0]
        self._answered = threading.Condition()
        self._network = drives.open_network(str(p["interface"]), str(p["channel"]))
        self._nodes, self._tpdo, self._rpdo = [], [], []
        import canopen

        for j, key in enumerate(("boom_node", "arm_node")):
            node_id = int(p[key])
            node = canopen.RemoteNode(node_id, drives.load_od(str(p["eds"]), node_id))
            self._network.add_node(node)
            tpdo, rpdo = drives.process_data(node)
            tpdo.add_callback(lambda pdo, j=j: self._on_tpdo(j, pdo))
            node.nmt.add_heartbeat_callback(lambda state, j=j: self._on_heartbeat(j, state))
            self._nodes.append(node)
            self._tpdo.append(tpdo)
            self._rpdo.append(rpdo)
        self._booted = [False, False]
        for node in self._nodes:
            node.nmt.send_command(drives.NMT_RESET_COMMUNICATION)
        with self._answered:
            self._answered.wait_for(lambda: all(self._booted), drives.BOOT_TIMEOUT_S)
        for j, node in enumerate(self._nodes):
            if not self._booted[j]:
                raise PlantFault(
                    f"{drives.JOINT_NAMES[j]} drive (node {node.id}) did not boot within"
                    f" {drives.BOOT_TIMEOUT_S:g} s on {p['interface']} {p['channel']}"
                    " (for the emulated drives: lab emulate canopen)"
                )

    def _on_heartbeat(self, j: int, state: int) -> None:
        """A drive's heartbeat (the network's thread): state 0 is its boot-up."""
        if state == 0:
            with self._answered:
                self._booted[j] = True
                self._answered.notify_all()

    def activate(self) -> None:
        """Zero duty, each joint's count read by SDO, the drives started; from here on ``read``
        takes the bus's frames itself
        (the network's thread stopped: no hand-over between threads on the loop's path)."""
        import can

        self.off()
        for j, node in enumerate(self._nodes):  # where each joint is, before the first SYNC
            try:
                self._counts[j] = node.sdo[drives.POSITION].raw
            except Exception as exc:
                raise PlantFault(
                    f"{drives.JOINT_NAMES[j]} drive (node {node.id}): reading its"
                    f" {drives.POSITION} by SDO: {exc}"
                ) from None
        for node in self._nodes:
            node.nmt.send_command(drives.NMT_START)
        self._started = time.monotonic()
        self._network.notifier.stop()
        self._network.notifier = None
        self._bus = self._network.bus
        self._sync = can.Message(arbitration_id=self._network.sync.cob_id, is_extended_id=False)
        self._position = {}  # TPDO COB-ID: joint, the count's byte offset and struct
        for j, tpdo in enumerate(self._tpdo):
            var = tpdo[drives.POSITION]
            layout = var.od.STRUCT_TYPES[var.od.data_type]
            self._position[tpdo.cob_id] = (j, var.offset // 8, layout)
        self._heartbeat = {0x700 + node.id: j for j, node in enumerate(self._nodes)}
        self._states = [drives.OPERATIONAL_STATE] * 2

    def _on_tpdo(self, j: int, pdo: Any) -> None:
        """A drive's TPDO before activation (the network's thread): its count."""
        with self._answered:
            self._counts[j] = pdo[drives.POSITION].raw

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        self._bus.send(self._sync)
        fresh = [False, False]
        deadline = time.perf_counter() + self._wait_s
        while not all(fresh) and (left := deadline - time.perf_counter()) > 0:
            frame = self._bus.recv(left)
            if frame is None:
                break
            if (pdo := self._position.get(frame.arbitration_id)) is not None:
                j, offset, layout = pdo
                self._counts[j] = layout.unpack_from(frame.data, offset)[0]
                fresh[j] = True
            elif (j := self._heartbeat.get(frame.arbitration_id)) is not None:
                self._states[j] = frame.data[0] & 0x7F
        counts = self._counts.copy()
        for j, node in enumerate(self._nodes):
            self._silent[j] = 0 if fresh[j] else self._silent[j] + 1
            if self._silent[j] >= int(self.params["silent_syncs"]):
                raise PlantFault(
                    f"{drives.JOINT_NAMES[j]} drive (node {node.id}) silent for"
                    f" {self._silent[j]} SYNCs"
                )
            state = self._states[j]
            if state != drives.OPERATIONAL_STATE and (
                time.monotonic() - self._started > HEARTBEAT_GRACE_S
            ):
                raise PlantFault(
                    f"{drives.JOINT_NAMES[j]} drive (node {node.id}) left the operational state"
                    f" (NMT state {state})"
                )
        return counts, counts * self._rad_per_count

    def write(self, duty: np.ndarray, dt: float) -> None:
        for rpdo, d in zip(self._rpdo, duty):
            rpdo[drives.DUTY].raw = round(float(np.clip(d, -1.0, 1.0)) * drives.DUTY_FULL)
            rpdo.transmit()

    def off(self) -> None:
        self.write(np.zeros(2), 0.0)

    def deactivate(self) -> None:
        self.off()
        for node in self._nodes:
            node.nmt.send_command(drives.NMT_PRE_OPERATIONAL)

    def cleanup(self) -> None:
        for node in self._nodes:
            node.nmt.send_command(drives.NMT_STOP)
        self._network.disconnect()
