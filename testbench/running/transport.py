"""The run's transport, chosen by the binding through the registry (`hil.transports`).

Whatever the transport, the loop gets an `ImpairedLink` (the same impairment layer, seeded
per link and direction) and a `PlantPort`; the controller is told the address to use; after
the run the transport reports what it counted and may leave files (a candump log).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hil import transports
from hil.binding import Binding
from hil.fmu.plant import FmuPlant
from hil.impair import DIRECTIONS, Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.link import Link
from hil.transports.base import PlantContext, PlantSide
from testbench.running.recorder import Recorder
from testbench.scenario.faults import tunable_vars
from testbench.scenario.schema import Scenario


def link_name(binding: Binding) -> str:
    """The link's name in the log (`/link/<name>/<direction>`)."""
    return transports.get(binding.transport).link_name


def impaired(scenario: Scenario, inner: Link, recorder: Recorder, name: str,
             bus_crc: bool = False) -> ImpairedLink:
    imps = {d: Impairment(scenario.impair.get(d, ImpairmentSpec()),
                          link_rng(scenario.seed, name, d)) for d in DIRECTIONS}
    return ImpairedLink(inner, imps["to_controller"], imps["to_plant"], recorder.copy,
                        clock=lambda: 0.0, bus_crc=bus_crc)


@contextmanager
def open_transport(scenario: Scenario, binding: Binding, plant: FmuPlant,
                   recorder: Recorder, out_dir: Path,
                   prebound: Link | None = None) -> Iterator[PlantSide]:
    """`prebound`: the plant's end the transport bound early (`prebind`), for it to use."""
    transport = transports.get(binding.transport)
    ctx = PlantContext(
        address=scenario.link.address, binding=binding,
        make_link=lambda inner, bus_crc: impaired(scenario, inner, recorder,
                                                  transport.link_name, bus_crc),
        read_outputs=plant.get_values, event=recorder.event, out_dir=out_dir,
        write_parameters=plant.set_values, tunable=tunable_vars(plant.md),
        options={"node_settings": scenario.thrusters.settings,
                 "thruster_faults": scenario.thrusters.faults,
                 "can_formats": scenario.can_formats, "link": scenario.link.options,
                 **({"prebound": prebound} if prebound is not None else {})})
    with transport.open_plant(ctx) as side:
        yield side
