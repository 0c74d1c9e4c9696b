"""What the lab's CANopen joint drives are, as their EDS says: the bus they share, each node's
object dictionary and process data, and the NMT commands both ends use.

A drive (``drive.eds``, CiA 301) sends TPDO1 on each SYNC, its encoder count (``Position
actual value``, 0x6064, INTEGER32), and takes RPDO1, the PWM duty (``PWM duty``, 0x2001,
INTEGER16, ``DUTY_FULL`` for a full duty extending), which it applies at the next SYNC. Its
heartbeat (0x700 + node id) carries its NMT state every ``Producer heartbeat time`` ms.
The COB-IDs and layouts come from the EDS (``PdoMap.read(from_od=True)``), never from here.

On python-can's ``udp_multicast`` interface (the emulator's virtual bus) every bus opened here
has a hop limit of 0: its datagrams never leave this host.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lab.core.plant import PlantFault
from lab.errors import one_line

DEFAULT_EDS = Path(__file__).with_name("drive.eds")
DUTY = "PWM duty"  # RPDO1's variable, as the EDS names it
POSITION = "Position actual value"  # TPDO1's
DUTY_FULL = 32767  # the RPDO duty of a full duty (1.0)
UDP_MULTICAST = "udp_multicast"
DEFAULT_CHANNEL = "239.74.163.2"  # python-can's udp_multicast IPv4 group
JOINT_NAMES = ("boom", "arm")
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x82
OPERATIONAL_STATE = 5  # a heartbeat's NMT state, operational
BOOT_TIMEOUT_S = 2.0  # how long a drive may take to boot after a reset of its communication


def eds_path(eds: str) -> Path:
    """The EDS file ``eds`` names ("": the lab's drive); PlantFault if it is not a file."""
    path = Path(eds).expanduser() if eds else DEFAULT_EDS
    if not path.is_file():
        raise PlantFault(f"EDS file not found: {path}")
    return path


def check(eds: str, nodes: tuple[int, int]) -> None:
    """ValueError naming the parameter unless the EDS is a file and the two node ids (each in
    1..127 by its declaration) differ: what the plant's table must hold before any run."""
    path = Path(eds).expanduser() if eds else DEFAULT_EDS
    if not path.is_file():
        raise ValueError(f"eds: file not found: {path}")
    if nodes[0] == nodes[1]:
        raise ValueError(f"arm_node: the boom drive's node id too ({nodes[0]}); they must differ")


def open_network(interface: str, channel: str) -> Any:
    """A connected ``canopen.Network`` on python-can's ``interface`` and ``channel``;
    PlantFault, one line, if the bus cannot be opened."""
    import can
    import canopen

    kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
    if interface == UDP_MULTICAST:
        kwargs["hop_limit"] = 0  # nothing leaves this host
    try:
        bus = can.Bus(**kwargs)
    except Exception as exc:
        raise PlantFault(f"CAN bus {interface} {channel}: {one_line(exc)}") from None
    network = canopen.Network(bus)
    network.connect()
    return network


def load_od(eds: str, node: int) -> Any:
    """The object dictionary of the drive at ``node`` from the EDS; PlantFault if unreadable."""
    import canopen

    path = eds_path(eds)
    try:
        return canopen.import_od(str(path), node)
    except Exception as exc:
        raise PlantFault(f"EDS {path}: {one_line(exc)}") from None


def process_data(node: Any) -> tuple[Any, Any]:
    """The node's TPDO1 and RPDO1 maps, as its object dictionary (the EDS) defines them; each
    subscribed on the node's network. PlantFault naming the variable the EDS lacks."""
    node.tpdo.read(from_od=True)
    node.rpdo.read(from_od=True)
    tpdo, rpdo = node.tpdo[1], node.rpdo[1]
    for pdo, name in ((tpdo, POSITION), (rpdo, DUTY)):
        if name not in [v.name for v in pdo.map]:
            raise PlantFault(f"node {node.id}: the EDS maps no {name!r} in {pdo.name}")
    return tpdo, rpdo
