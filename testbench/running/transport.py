"""The run's transport, chosen by the binding: MAVLink over UDP or CAN through python-can.

Either way the loop gets an `ImpairedLink` (the same impairment layer) and a `PlantPort`;
the controller is told the address to use; after the run the transport reports what it
counted (bus load and rejections for CAN) and may leave files (a candump log).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from hil.binding import Binding
from hil.fmu.plant import FmuPlant
from hil.impair import DIRECTIONS, Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.plant_port import PlantPort
from hil.transports.mavlink.plant_port import MavlinkPlantPort
from hil.transports.mavlink.udp import Address, UdpLink
from testbench.running.recorder import Recorder
from testbench.scenario.schema import Scenario

LINK_NAMES = {"mavlink": "mav0", "can": "can0"}


@dataclass
class Transport:
    link: ImpairedLink
    port: PlantPort
    address: str  # what the controller is given as --link
    name: str  # the link's name in the log
    stats: dict = field(default_factory=dict)


def impaired(scenario: Scenario, inner, recorder: Recorder, name: str,
             bus_crc: bool = False) -> ImpairedLink:
    imps = {d: Impairment(scenario.impair.get(d, ImpairmentSpec()),
                          link_rng(scenario.seed, name, d)) for d in DIRECTIONS}
    return ImpairedLink(inner, imps["to_controller"], imps["to_plant"], recorder.copy,
                        clock=lambda: 0.0, bus_crc=bus_crc)


@contextmanager
def open_transport(scenario: Scenario, binding: Binding, plant: FmuPlant,
                   recorder: Recorder, out_dir: Path) -> Iterator[Transport]:
    if binding.transport == "can":
        with _can(scenario, binding, plant, recorder, out_dir) as t:
            yield t
        return
    address = scenario.link.address
    udp = UdpLink.listen(Address.parse("udp:127.0.0.1:0" if address == "auto" else address))
    link = impaired(scenario, udp, recorder, LINK_NAMES["mavlink"])
    try:
        yield Transport(link, MavlinkPlantPort(link, binding), str(udp.local_address),
                        LINK_NAMES["mavlink"])
    finally:
        link.close()


@contextmanager
def _can(scenario: Scenario, binding: Binding, plant: FmuPlant, recorder: Recorder,
         out_dir: Path) -> Iterator[Transport]:
    from hil.transports.can.codec import CanCodec
    from hil.transports.can.link import CanAddress, CanLink
    from hil.transports.can.plant_port import CanPlantPort

    session = binding.can
    text = scenario.link.address
    address = CanAddress.fresh() if text == "auto" else CanAddress.parse(text)
    holder: list[ImpairedLink] = []  # the bus counts load on the link's clock (sim time)
    bus = CanLink(address, expected=CanCodec(session.can.dbc).frame_lengths(),
                  bitrate=session.can.bitrate, record=True,
                  clock=lambda: holder[0].time() if holder else 0.0)
    link = impaired(scenario, bus, recorder, LINK_NAMES["can"], bus_crc=True)
    holder.append(link)
    try:
        port = CanPlantPort(link, session, actuators=binding.actuators,
                            read_outputs=plant.get_values,
                            node_settings=scenario.thrusters.settings,
                            thruster_faults=scenario.thrusters.faults, events=recorder.event)
    except Exception:
        link.close()
        raise
    t = Transport(link, port, str(address), LINK_NAMES["can"])
    try:
        yield t
    finally:
        link.close()
        t.stats = {"bus": {**bus.stats(), "crc_errors": dict(link.crc_errors)},
                   "port": port.stats(),
                   "candump": str(bus.export(out_dir / "can.log"))}
