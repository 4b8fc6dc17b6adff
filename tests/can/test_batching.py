"""Batch datagrams on the host-local udp_multicast bus: the same frames in the same order in
fewer datagrams, only to a peer whose bus reads them, and own datagrams dropped before
they are unpacked (by the kernel's socket filter, or in user space where there is none)."""

from __future__ import annotations

import can
import msgpack

from hil.link import Frame
from hil.transports.can.codec import CanProtocol
from hil.transports.can.link import CanAddress, CanLink
from hil.transports.can.local_bus import BATCH_TAG_SUFFIX, HostLocalMulticastBus


def _frames(protocol: CanProtocol, n: int) -> list[Frame]:
    return [protocol.command_frames(k, {"thrust_1": 3.0 * k})[0] for k in range(n)]


def _introduce(a: CanLink, b: CanLink, protocol: CanProtocol) -> None:
    """Each link hears the other once (a link batches only to a peer it knows)."""
    for tx, rx in ((a, b), (b, a)):
        tx.send(protocol.sync_frame(0, 0.0))
        assert rx.recv(5.0) is not None


def test_a_burst_to_a_peer_that_reads_batches_is_one_datagram(protocol: CanProtocol) -> None:
    address = CanAddress.fresh()
    with CanLink(address, batch=True) as tx, CanLink(address) as rx:
        assert tx.tag.endswith(BATCH_TAG_SUFFIX) and rx.tag.endswith(BATCH_TAG_SUFFIX)
        _introduce(tx, rx, protocol)
        before = tx.stats()["datagrams_sent"]
        frames = _frames(protocol, 20)  # a msgpack array 16 (more than a fixarray's 15)
        for f in frames:
            tx.send(f)
        assert rx.recv(0.2) is None  # they wait in tx until it receives, flushes or closes
        tx.flush()
        got = [rx.recv(5.0) for _ in frames]
        assert [(g.can_id, g.data) for g in got if g] == [(f.can_id, f.data) for f in frames]
        assert tx.stats()["datagrams_sent"] - before == 1
        frames = _frames(protocol, 70)  # more than one batch holds: two datagrams
        for f in frames:
            tx.send(f)
        tx.flush()
        got = [rx.recv(5.0) for _ in frames]
        assert [(g.can_id, g.data) for g in got if g] == [(f.can_id, f.data) for f in frames]
        assert tx.stats()["datagrams_sent"] - before == 3
        assert tx.sent == 91 and rx.received == 91 and rx.rejections.total == 0
        assert rx.recv(0.2) is None  # nothing twice
        # the sender's own datagrams never reached its socket: the kernel dropped them
        assert tx.recv(0.2) is None
        stats = tx.stats()
        assert stats["own_datagrams_filtered"] and stats["datagrams_received"] == 1
        assert stats["own_datagrams_dropped"] == 0 and tx.rejections.total == 0


def test_a_poll_flushes_the_batch(protocol: CanProtocol) -> None:
    """A receive that does not wait (timeout 0) flushes too: a lockstep plant whose
    controller stalled or died only polls, and its frames must still leave."""
    address = CanAddress.fresh()
    with CanLink(address, batch=True) as tx, CanLink(address) as rx:
        _introduce(tx, rx, protocol)
        before = tx.stats()["datagrams_sent"]
        first = _frames(protocol, 3)
        for f in first:
            tx.send(f)
        assert rx.recv(0.2) is None  # batched: still waiting in tx
        assert tx.recv(0.0) is None  # a poll: they leave, as one datagram
        got = [rx.recv(5.0) for _ in first]
        assert [(g.can_id, g.data) for g in got if g] == [(f.can_id, f.data) for f in first]
        assert tx.stats()["datagrams_sent"] - before == 1 and not tx._out


def _old_node(address: CanAddress, protocol: CanProtocol, tag: str) -> HostLocalMulticastBus:
    """A bus that says `tag` to `address` (a node of an older version, by its tag)."""
    assert address.port is not None
    node = HostLocalMulticastBus(address.channel, address.port)
    node.send(can.Message(arbitration_id=0x080, data=protocol.sync_frame(0, 0.0).data,
                          is_extended_id=False, channel=tag))
    return node


def test_a_peer_of_the_first_batch_format_gets_batches_it_reads(protocol: CanProtocol) -> None:
    """A peer whose tag ends `.b` (it reads fixarrays of at most 15 frames in 4 kB
    datagrams) gets batches of that form; a `.b2` peer gets array-16 batches up to 8 kB."""
    frames = _frames(protocol, 40)
    for tag, form in (("old.b", [15, 15, 10]), ("new" + BATCH_TAG_SUFFIX, [40])):
        address = CanAddress.fresh()
        with CanLink(address, batch=True) as tx, _old_node(address, protocol, tag) as node:
            assert tx.recv(5.0) is not None and tx.peer == tag and tx._batching()
            for f in frames:
                tx.send(f)
            tx.flush()
            counts, got = [], []
            for _ in form:
                data = node._recv_datagram(5.0)
                assert data is not None
                if tag == "old.b":  # what the first format's reader takes
                    assert 0x91 <= data[0] <= 0x9F and len(data) <= 4096
                items = msgpack.unpackb(data, raw=False)
                counts.append(len(items))
                got.extend((m["arbitration_id"], m["data"]) for m in items)
            assert counts == form and node._recv_datagram(0.2) is None
            assert got == [(f.can_id, f.data) for f in frames]


def test_own_datagrams_dropped_in_user_space_without_the_kernel_filter() -> None:
    """Where the kernel takes no socket filter, the bus sends from its one socket and drops
    its own datagrams, byte for byte, before unpacking them; a peer gets them all."""
    address = CanAddress.fresh()
    assert address.port is not None
    with HostLocalMulticastBus(address.channel, address.port, kernel_filter=False) as plain, \
            HostLocalMulticastBus(address.channel, address.port) as peer:
        assert not plain.own_filtered and peer.own_filtered
        plain.send_packed([plain.pack(0x100 + k, bytes([k]), "plain") for k in range(3)])
        got = [peer.recv_raw(5.0) for _ in range(3)]
        assert got == [(0x100 + k, bytes([k]), "plain") for k in range(3)]
        assert plain.recv_raw(0.2) is None
        assert plain.datagrams_received == 1 and plain.own_dropped == 1
        peer.send_packed([peer.pack(0x200, b"\x01", "peer")])
        assert plain.recv_raw(5.0) == (0x200, b"\x01", "peer")
        assert peer.recv_raw(0.2) is None and peer.datagrams_received == 1


def test_no_batch_to_a_peer_that_does_not_say_it_reads_them(protocol: CanProtocol) -> None:
    """A python-can style node (its channel tag without the suffix) gets one frame a
    datagram, which python-can's own udp_multicast reads."""
    address = CanAddress.fresh()
    with CanLink(address, batch=True) as tx, \
            HostLocalMulticastBus(address.channel, address.port) as plain:
        plain.send(can.Message(arbitration_id=0x080, data=protocol.sync_frame(0, 0.0).data,
                               is_extended_id=False, channel="other-node"))
        assert tx.recv(5.0) is not None and tx.peer == "other-node"
        frames = _frames(protocol, 4)
        for f in frames:
            tx.send(f)
        got = [plain.recv(5.0) for _ in frames]
        assert [(m.arbitration_id, bytes(m.data)) for m in got if m] == [
            (f.can_id, f.data) for f in frames]
        assert plain.datagrams_received == 4  # its own SYNC never came back to its socket
        assert plain.own_filtered and plain.own_dropped == 0


def test_batching_asked_per_send(protocol: CanProtocol) -> None:
    """`batch` as a callable (the plant's: lockstep yes, realtime no) is asked every send."""
    address = CanAddress.fresh()
    allowed = [False]
    with CanLink(address, batch=lambda: allowed[0]) as tx, CanLink(address) as rx:
        _introduce(tx, rx, protocol)
        start = tx.stats()["datagrams_sent"]
        for f in _frames(protocol, 3):
            tx.send(f)
        assert tx.stats()["datagrams_sent"] - start == 3  # each left at once
        allowed[0] = True
        for f in _frames(protocol, 3):
            tx.send(f)
        assert tx.stats()["datagrams_sent"] - start == 3
        tx.close()  # closing flushes what waits
        assert tx.stats()["datagrams_sent"] - start == 4
        assert sum(rx.recv(5.0) is not None for _ in range(6)) == 6


def test_a_named_group_without_batch_stays_readable_by_stock_python_can(
        protocol: CanProtocol) -> None:
    """Only a group marked `?batch` (a run's own fresh one) carries batch datagrams: on a
    group a user names, a stock python-can listener decodes every frame."""
    fresh = CanAddress.fresh()
    assert fresh.batch and str(fresh).endswith("?batch")
    assert CanAddress.parse(str(fresh)) == fresh
    named = CanAddress("udp_multicast", fresh.channel, fresh.port)  # as a scenario names it
    assert not CanAddress.parse(str(named)).batch
    stock = can.Bus(interface="udp_multicast", channel=named.channel, port=named.port)
    try:
        with CanLink(named, batch=True) as tx, CanLink(named) as rx:
            _introduce(tx, rx, protocol)
            assert not tx._batching()
            for f in _frames(protocol, 5):
                tx.send(f)
            got = []
            while len(got) < 5 + 2:  # the introductions too
                msg = stock.recv(2.0)
                assert msg is not None, f"stock listener got {len(got)} frames"
                got.append(msg)
    finally:
        stock.shutdown()
