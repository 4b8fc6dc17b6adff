"""The controller side of the MAVLink link: what a controller process needs and nothing more.

The serve loop is `hil.endpoint.ControllerEndpoint`'s; this class says it in MAVLink: BOOT
and ACTIVE are HEARTBEATs, a sample is the binding's state messages completed by the one that
marks it (default ODOMETRY, its `time_usec`), handed to the controller as every bound state
signal by binding name; the answer is NAMED_VALUE_FLOAT telemetry, the carrier, then the one
command message carrying the sample's time (default HIL_ACTUATOR_CONTROLS); the plant ends
the run with a HEARTBEAT whose system status is POWEROFF (`messages.controller`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hil.binding import load_binding
from hil.endpoint import ControllerEndpoint as _Base
from hil.endpoint import StepFn
from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import links
from hil.transports.mavlink.links.burst import send_burst
from hil.transports.mavlink.messages.controller import ControllerMessages
from hil.transports.mavlink.messages.section import MessageMap
from hil.transports.mavlink.options import LinkOptions
from hil.transports.mavlink.peers import ControllerScreen

__all__ = ["ControllerEndpoint", "Sample", "StepFn"]

_NAMED_VALUE = mc.mav.MAVLink_named_value_float_message
_ACTUATOR_CONTROLS = mc.mav.MAVLink_hil_actuator_controls_message


@dataclass
class Sample:
    t: float
    signals: dict[str, float]


class ControllerEndpoint(_Base):
    def __init__(self, link: str, binding: str | Path, idle_timeout: float = 30.0) -> None:
        """`link`: the plant's address (udp, tcp) or the controller's serial device, with
        the options the testbench adds (signing key file, identities) as a query."""
        self.binding = load_binding(binding)
        mm = self.binding.transport_binding
        self.messages = ControllerMessages(mm if isinstance(mm, MessageMap) else MessageMap(),
                                           self.binding.actuators)
        self._kinds = self.messages.kinds
        self._names: dict[str, bytes] = {}
        address = links.Address.parse(link)
        self.options = opts = LinkOptions.from_address(address)
        me = opts.controller
        self.codec = mc.MavlinkCodec(me.system, me.component, opts.key())
        inner = links.connect(address.bare())
        self.screen = ControllerScreen(opts.plant, inner, opts.verifier())
        super().__init__(inner, idle_timeout)

    def _on_frame(self, frame: Frame) -> Sample | None:
        newest = None
        for msg in self.screen.messages(frame, self.codec.decode):  # the plant's only
            kind = msg.get_type()
            if kind in self._kinds:
                got = self.messages.on_message(msg)
                if got is not None:
                    newest = Sample(*got)
            elif kind == "HEARTBEAT" and msg.system_status == mc.mav.MAV_STATE_POWEROFF:
                self._plant_poweroff()
        return newest

    def _announce(self) -> None:
        msg = mc.heartbeat("", onboard_computer=True, booting=True)
        msg.type = self.options.controller.mav_type  # the identity the plant expects
        self.link.send(self.codec.encode(msg))

    def _heartbeat(self, t: float) -> None:
        msg = mc.heartbeat("", onboard_computer=True)
        msg.type = self.options.controller.mav_type
        self.link.send(self.codec.encode(msg))

    def _goodbye(self) -> None:
        self.screen.report()  # what was refused, in the controller's log

    def _send_answer(self, sample: Sample, command: dict[str, float],
                     telemetry: dict[str, float]) -> None:
        """Telemetry, then the carrier and the one command message for this sample (physical
        units, by signal name, into the binding's fields). Every frame is packed first and
        then sent as one burst (one system call where the link can): the plant waiting for
        the command wakes once for the whole answer, not once per frame."""
        t = sample.t
        fields = self.messages.command_fields(t, command)
        if fields is None:
            encode = self.codec.encode
            frames = [encode(mc.named_value(t, name, value))
                      for name, value in telemetry.items()]
            frames += [encode(msg) for msg in self.messages.answer(t, command)]
            send_burst(self.link, frames)
            return
        # the same bytes without the message objects (`codec.named_value`, `actuator_controls`)
        encode_fields, names = self.codec.encode_fields, self._names
        ms = int(round(t * 1e3))
        frames = [Frame(encode_fields(_NAMED_VALUE, (ms, names.get(name) or self._name(name),
                                                     float(value))))
                  for name, value in telemetry.items()]
        frames.append(Frame(encode_fields(_ACTUATOR_CONTROLS, fields)))
        send_burst(self.link, frames)

    def _name(self, name: str) -> bytes:
        """A telemetry name as NAMED_VALUE_FLOAT carries it (10 bytes at most), kept."""
        if len(self._names) > 256:
            self._names.clear()
        got = self._names[name] = name.encode()[:10]
        return got
