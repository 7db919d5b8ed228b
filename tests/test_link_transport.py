"""The link end to end over real transports: a pty, a TCP socket (pyserial socket://) and python-can's virtual bus."""

from __future__ import annotations

import socket
import threading
import uuid

import pytest

from firmware_py.link.server import LinkServer
from shared.link import messages
from shared.link.auth import MemoryCounterStore, RobotAuth
from shared.link.client import LinkClient
from shared.link.errors import LinkTimeoutError, RefusedError, TransportError
from shared.link.messages import Refusal
from shared.link.transport import CanTransport, PtyTransport, Transport, open_transport, parse_can_url
from shared.schema import Design, Gait, nominal_design

KEY = b"s" * 32


class EchoHandler:
    def handle(self, request):
        if request.type == "push":
            if request.body["design"]["gait"]["period_s"] > 2.5:
                raise Refusal(messages.INVALID_DESIGN, "too slow")
            return {"stored": request.body["design"]}
        return {"type": request.type}


@pytest.fixture
def pty_robot():
    announced = []
    transport = open_transport("pty", role="robot", announce=announced.append)
    server = LinkServer(EchoHandler(), RobotAuth(KEY, MemoryCounterStore()), transport, log=lambda _: None)
    server.start()
    yield announced[0].split(" ", 1)[1], server
    server.stop()
    transport.close()


def test_pty_link_announces_its_path_and_serves_requests(pty_robot):
    path, server = pty_robot
    with LinkClient(open_transport(path), KEY, timeout_s=1.0) as client:
        assert client.ping() == {"type": "ping"}
        design = nominal_design()
        assert client.push(design)["stored"] == design.to_dict()
    assert server.stats.acks == 2


def test_pty_link_refusal_reaches_the_laptop_with_its_reason(pty_robot):
    path, _ = pty_robot
    with LinkClient(open_transport(path), KEY, timeout_s=1.0) as client:
        with pytest.raises(RefusedError) as info:
            client.push(Design(Gait(2.9, 0.42, 0.0, 40.0)))
    assert info.value.reason == messages.INVALID_DESIGN and "too slow" in str(info.value)


def test_wrong_key_over_the_pty_is_refused_as_bad_key(pty_robot):
    path, server = pty_robot
    with LinkClient(open_transport(path), b"w" * 32, timeout_s=1.0) as client:
        with pytest.raises(RefusedError) as info:
            client.ping()
    assert info.value.reason == messages.BAD_KEY


def test_a_silent_robot_is_a_timeout_that_is_also_a_timeout_error():
    robot = PtyTransport()
    try:
        with LinkClient(open_transport(robot.path), timeout_s=0.2, attempts=2) as client:
            with pytest.raises(LinkTimeoutError) as info:
                client.status()
        assert isinstance(info.value, TimeoutError) and "2 attempts" in str(info.value)
    finally:
        robot.close()


def test_laptop_cannot_open_pty_and_bad_ports_are_clear():
    with pytest.raises(TransportError, match="robot"):
        open_transport("pty", role="laptop")
    with pytest.raises(TransportError, match="cannot open"):
        open_transport("/dev/does-not-exist-rhex")


class _SocketTransport(Transport):
    """The robot's end of an accepted TCP connection (the laptop uses pyserial's socket://)."""

    def __init__(self, sock):
        self.sock = sock
        self.sock.settimeout(0.1)

    def write(self, data):
        self.sock.sendall(data)

    def read(self, timeout_s):
        try:
            return self.sock.recv(4096)
        except TimeoutError:
            return b""

    def close(self):
        self.sock.close()


def test_socket_url_link_through_pyserial():
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    holder = {}

    def accept():
        conn, _ = listener.accept()
        holder["transport"] = _SocketTransport(conn)
        holder["server"] = LinkServer(EchoHandler(), RobotAuth(None, insecure=True), holder["transport"], log=lambda _: None)
        holder["server"].start()

    t = threading.Thread(target=accept)
    t.start()
    with LinkClient(open_transport(f"socket://127.0.0.1:{port}"), timeout_s=1.0) as client:
        t.join(2)
        assert client.status() == {"type": "status"}
    holder["server"].stop()
    holder["transport"].close()
    listener.close()


def test_can_url_is_parsed_with_base_id_and_bus_arguments():
    assert parse_can_url("can://socketcan/can0") == ("socketcan", "can0", 0x5A0, {})
    assert parse_can_url("can://slcan//dev/ttyACM0?id=0x123&bitrate=500000") == (
        "slcan", "/dev/ttyACM0", 0x123, {"bitrate": 500000})
    with pytest.raises(TransportError):
        parse_can_url("can://virtual")
    with pytest.raises(TransportError):
        parse_can_url("can://virtual/x?id=zz")


def test_can_virtual_link_carries_the_byte_stream_with_sequence_numbers():
    url = f"can://virtual/rhex-{uuid.uuid4().hex}"
    robot = open_transport(url, role="robot")
    server = LinkServer(EchoHandler(), RobotAuth(KEY, MemoryCounterStore()), robot, log=lambda _: None)
    server.start()
    try:
        with LinkClient(open_transport(url, role="laptop"), KEY, timeout_s=1.0) as client:
            design = nominal_design()
            assert client.push(design)["stored"] == design.to_dict()
            assert client.status() == {"type": "status"}
            assert isinstance(client.transport, CanTransport)
            assert client.transport.tx_id == 0x5A0 and client.transport.rx_id == 0x5A1
    finally:
        server.stop()
        robot.close()


def test_can_lost_frame_damages_one_link_frame_only_and_duplicates_are_dropped():
    import can

    channel = f"rhex-{uuid.uuid4().hex}"
    tx_bus = can.Bus(interface="virtual", channel=channel)
    rx = CanTransport(can.Bus(interface="virtual", channel=channel), tx_id=0x10, rx_id=0x11)
    from shared.link.framing import FrameDecoder, encode_frame

    frames = [can.Message(arbitration_id=0x11, data=bytes([seq]) + chunk, is_extended_id=False)
              for seq, chunk in enumerate(_chunks(encode_frame(b"A" * 30) + encode_frame(b"B" * 10)))]
    sent = [m for i, m in enumerate(frames) if i != 1]   # lose one frame of the first link frame
    sent.insert(3, sent[2])                              # and duplicate another
    for m in sent:
        tx_bus.send(m)
    data = b""
    while True:
        chunk = rx.read(0.2)
        if not chunk:
            break
        data += chunk
    out = FrameDecoder().feed(data)
    assert out[-1] == b"B" * 10
    assert all(not isinstance(x, bytes) or x == b"B" * 10 for x in out)
    assert rx.gaps == 1 and rx.duplicates == 1
    rx.close()
    tx_bus.shutdown()


def _chunks(data, n=7):
    return [data[i:i + n] for i in range(0, len(data), n)]
