"""The DDS link (Cyclone DDS 0.10.x, the robot's own middleware): one participant on a domain,
bound to one network interface, publishing one topic and subscribing to another.

The controller publishes `rt/lowcmd` and reads `rt/lowstate`; the simulated robot the reverse.
Writers are reliable (they match a reliable or a best-effort reader on the robot); readers are
best-effort (they match any writer) and keep the newest `depth` samples.
"""

from __future__ import annotations

import socket
from typing import Any

from dbhl.errors import DbhlError

LOWCMD_TOPIC = "rt/lowcmd"
LOWSTATE_TOPIC = "rt/lowstate"
INSTALL_HINT = ("DDS support is not installed: `apt install cyclonedds-dev`, then "
                "`make deploy-deps` (README: Deployment)")


def require_dds() -> None:
    """A one-line error naming what to install when cyclonedds cannot be imported."""
    try:
        import cyclonedds.domain  # noqa: F401
        import cyclonedds.idl  # noqa: F401
    except ImportError as err:  # also an installed binding whose libddsc is missing
        raise DbhlError(f"{INSTALL_HINT} ({err})") from err


def network_interfaces() -> list[str]:
    return [name for _, name in socket.if_nameindex()]


def check_interface(name: str) -> None:
    names = network_interfaces()
    if name not in names:
        raise DbhlError(f"unknown network interface {name!r}; this machine has: "
                        f"{', '.join(names)}")


def interface_config(interface: str) -> str:
    """Cyclone's XML configuration selecting one interface (on `lo` Cyclone disables multicast
    and still discovers peers on the same host)."""
    return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
            f"<NetworkInterface name=\"{interface}\" priority=\"default\" multicast=\"default\"/>"
            "</Interfaces></General></Domain></CycloneDDS>")


class DdsLink:
    """Publish `send_type` on `send_topic`, take `recv_type` from `recv_topic`."""

    def __init__(self, domain: int, interface: str, *, send_topic: str, send_type: type,
                 recv_topic: str, recv_type: type, depth: int = 1) -> None:
        require_dds()
        check_interface(interface)
        if not 0 <= domain <= 232:
            raise DbhlError(f"DDS domain {domain} is out of range; allowed: 0..232")
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.domain_id, self.interface = domain, interface
        self._domain = Domain(domain, interface_config(interface))  # kept alive with the link
        self.participant = DomainParticipant(domain)
        send = Topic(self.participant, send_topic, send_type)
        recv = Topic(self.participant, recv_topic, recv_type)
        self.writer = DataWriter(self.participant, send, qos=Qos(
            Policy.Reliability.Reliable(max_blocking_time=0), Policy.History.KeepLast(1)))
        self.reader = DataReader(self.participant, recv, qos=Qos(
            Policy.Reliability.BestEffort, Policy.History.KeepLast(depth)))

    def send(self, msg: Any) -> None:
        self.writer.write(msg)

    def receive(self) -> list[Any]:
        """Every sample that arrived since the last call (at most `depth`), oldest first;
        no-data samples (a peer's writer going away) are left out."""
        from cyclonedds.sub import InvalidSample

        return [s for s in self.reader.take(N=64) if not isinstance(s, InvalidSample)]

    def receive_latest(self) -> Any | None:
        samples = self.receive()
        return samples[-1] if samples else None

    def close(self) -> None:
        # deleting the participant frees its readers, writers and topics
        del self.writer, self.reader, self.participant
