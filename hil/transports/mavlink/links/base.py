"""MAVLink link addresses and the base of its links (see `hil.transports.mavlink.links`)."""


from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode

from hil.link import Frame, Link

SCHEMES = ("udp", "tcp", "serial")
HELP = ("'udp:HOST:PORT' (port 0 picks a free one), 'tcp:HOST:PORT' or "
        "'serial:DEVICE:BAUD'")
OPTIONS = ("signing_key", "system", "component", "type", "plant_system", "plant_component")
MAX_BAUD = 20_000_000
BITS_PER_BYTE = 10  # a UART byte: start bit, 8 data bits, stop bit


@dataclass(frozen=True)
class Address:
    """`udp:HOST:PORT`, `tcp:HOST:PORT` (host may be `[::1]`) or `serial:DEVICE:BAUD`; for
    serial, `host` is the device and `port` the baud rate."""

    scheme: str
    host: str
    port: int
    options: tuple[tuple[str, str], ...] = ()

    @classmethod
    def parse(cls, text: str) -> Address:
        body, _, query = text.partition("?")
        scheme, _, rest = body.partition(":")
        where, _, number = rest.rpartition(":")
        if scheme not in SCHEMES or not where or not number.isdigit():
            raise ValueError(f"link address {text!r}: expected {HELP}")
        port = int(number)
        if scheme == "serial":
            if not 1 <= port <= MAX_BAUD:
                raise ValueError(f"link address {text!r}: baud rate {port} is not in "
                                 f"1..{MAX_BAUD}")
        elif port > 65535:
            raise ValueError(f"link address {text!r}: port {port} is above 65535")
        if scheme != "serial":
            where = where[1:-1] if where.startswith("[") and where.endswith("]") else where
            if not where or ("[" in where or "]" in where):
                raise ValueError(f"link address {text!r}: expected {HELP}")
        try:
            options = tuple(parse_qsl(query, keep_blank_values=True, strict_parsing=True)
                            ) if query else ()
        except ValueError:
            raise ValueError(f"link address {text!r}: options after '?' must be "
                             "key=value&key=value") from None
        bad = [k for k, _ in options if k not in OPTIONS]
        if bad:
            raise ValueError(f"link address {text!r}: unknown option {bad[0]!r}; known: "
                             f"{', '.join(OPTIONS)}")
        return cls(scheme, where, port, options)

    @property
    def device(self) -> str:
        return self.host

    @property
    def baud(self) -> int:
        return self.port

    def option(self, name: str, default: str | None = None) -> str | None:
        return dict(self.options).get(name, default)

    def with_options(self, **options: str) -> Address:
        merged = {**dict(self.options), **{k: v for k, v in options.items() if v}}
        return Address(self.scheme, self.host, self.port, tuple(merged.items()))

    def bare(self) -> Address:
        return Address(self.scheme, self.host, self.port)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host and self.scheme != "serial" else self.host
        text = f"{self.scheme}:{host}:{self.port}"
        return f"{text}?{urlencode(self.options)}" if self.options else text


class PeerLink(Link):
    """A link whose received frames name their `source` and that can answer any of them;
    it counts what crosses it (`stats`)."""

    wire_s_per_byte = 0.0  # time a byte takes on the wire (serial), 0 on a network

    def __init__(self) -> None:
        super().__init__()
        self.frames_in = self.bytes_in = self.frames_out = self.bytes_out = 0

    @property
    def local_address(self) -> Address:
        raise NotImplementedError

    @property
    def peer_source(self) -> str | None:
        """The source `send` writes to (None: no peer yet)."""
        return None

    def set_peer(self, source: str | None) -> None:
        """Where `send` writes from now on (the controller the peer table chose)."""

    def send_to(self, frame: Frame, source: str) -> None:
        """Write a frame to one source (a ground station watching)."""

    def stats(self) -> dict:
        """Frames and bytes each way; on a serial line, the seconds its bytes took."""
        out: dict[str, object] = {
               "frames_in": self.frames_in, "bytes_in": self.bytes_in,
               "frames_out": self.frames_out, "bytes_out": self.bytes_out}
        if self.wire_s_per_byte:  # the line's share per direction: the audit (log time)
            out["wire_ms_per_byte"] = self.wire_s_per_byte * 1e3
            out["wire_busy_s_in"] = self.bytes_in * self.wire_s_per_byte
            out["wire_busy_s_out"] = self.bytes_out * self.wire_s_per_byte
        return out
