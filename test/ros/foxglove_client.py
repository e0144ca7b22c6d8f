"""A small client of the Foxglove WebSocket protocol, for the tests.

The protocol was named ``foxglove.websocket.v1``; servers built on foxglove-sdk (0.30 here, and
foxglove_bridge 3) accept it only under its new name ``foxglove.sdk.v1``, the same messages.
This client offers both, as the Foxglove app does, and speaks it with the ``websockets``
package: reads
``serverInfo`` and ``advertise``, sends ``subscribe``, and takes the binary message-data frames
(opcode 1, uint32 subscription id, uint64 log time in ns, the payload). Payloads are decoded by
their channel's advertised schema: JSON, or protobuf with the FileDescriptorSet the channel
carries (read here with a minimal protobuf wire-format reader, so no protobuf package is
needed).
"""
from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import struct
import threading
import time
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

#: The subprotocols offered, the server's choice first.
SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
MESSAGE_DATA = 0x01
_HEADER = struct.Struct('<BIQ')

# FieldDescriptorProto types (google/protobuf/descriptor.proto)
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL, _STRING = range(1, 10)
_MESSAGE, _BYTES, _UINT32, _ENUM, _SFIXED32, _SFIXED64, _SINT32, _SINT64 = range(11, 19)
_REPEATED = 3


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, pos


def _fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """Return the (field number, wire type, raw value) of a protobuf message, in order."""
    out = []
    pos = 0
    while pos < len(buf):
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            value, pos = buf[pos:pos + 8], pos + 8
        elif wire == 2:
            n, pos = _varint(buf, pos)
            value, pos = buf[pos:pos + n], pos + n
        elif wire == 5:
            value, pos = buf[pos:pos + 4], pos + 4
        else:
            raise ValueError(f'wire type {wire} not supported')
        out.append((number, wire, value))
    return out


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value >> (bits - 1) else value


def _scalar(kind: int, wire: int, raw: Any) -> Any:
    if kind == _DOUBLE:
        return struct.unpack('<d', raw)[0]
    if kind == _FLOAT:
        return struct.unpack('<f', raw)[0]
    if kind in (_FIXED64, _SFIXED64):
        return struct.unpack('<Q' if kind == _FIXED64 else '<q', raw)[0]
    if kind in (_FIXED32, _SFIXED32):
        return struct.unpack('<I' if kind == _FIXED32 else '<i', raw)[0]
    if kind in (_SINT32, _SINT64):
        return (raw >> 1) ^ -(raw & 1)
    if kind in (_INT32, _INT64, _ENUM):
        return _signed(raw, 64)
    if kind == _BOOL:
        return bool(raw)
    return raw  # uint32, uint64


_FIXED_WIDTH = {_DOUBLE: 8, _FIXED64: 8, _SFIXED64: 8, _FLOAT: 4, _FIXED32: 4, _SFIXED32: 4}


class ProtobufSchema:
    """The message types of a FileDescriptorSet, to decode payloads into dicts."""

    def __init__(self, descriptor_set: bytes) -> None:
        """Read every message type (with nested ones) of the set."""
        self.types: dict[str, dict[int, tuple[str, int, str, bool]]] = {}
        for number, _, file_bytes in _fields(descriptor_set):
            if number != 1:
                continue
            file_fields = _fields(file_bytes)
            package = next((v.decode() for n, _, v in file_fields if n == 2), '')
            for n, _, message in file_fields:
                if n == 4:
                    self._message(package, message)

    def _message(self, scope: str, data: bytes) -> None:
        parts = _fields(data)
        name = next(v.decode() for n, _, v in parts if n == 1)
        full = f'{scope}.{name}' if scope else name
        fields = {}
        for n, _, value in parts:
            if n == 2:
                f = {k: v for k, _, v in _fields(value)}
                fields[f[3]] = (f[1].decode(), f[5], f.get(6, b'').decode().lstrip('.'),
                                f.get(4) == _REPEATED)
            elif n == 3:
                self._message(full, value)
        self.types[full] = fields

    def decode(self, type_name: str, data: bytes) -> dict[str, Any]:
        """Decode a payload of type ``type_name`` (e.g. 'foxglove.PoseInFrame').

        Fields absent from the payload (protobuf's defaults) are absent from the dict, but for
        repeated fields, which are empty lists.
        """
        spec = self.types[type_name]
        out: dict[str, Any] = {name: [] for name, _, _, rep in spec.values() if rep}
        for number, wire, raw in _fields(data):
            if number not in spec:
                continue
            name, kind, sub, repeated = spec[number]
            if kind == _MESSAGE:
                values = [self.decode(sub, raw)]
            elif kind == _STRING:
                values = [raw.decode()]
            elif kind == _BYTES:
                values = [bytes(raw)]
            elif wire == 2:  # packed repeated scalars
                values = []
                pos = 0
                width = _FIXED_WIDTH.get(kind)
                while pos < len(raw):
                    if width:
                        item, pos = raw[pos:pos + width], pos + width
                    else:
                        item, pos = _varint(raw, pos)
                    values.append(_scalar(kind, wire, item))
            else:
                values = [_scalar(kind, wire, raw)]
            if repeated:
                out[name].extend(values)
            else:
                out[name] = values[-1]
        return out


@dataclasses.dataclass
class Received:
    """One message from the server: its channel's topic, log time (ns), decoded payload."""

    topic: str
    log_time: int
    message: dict[str, Any]


class FoxgloveClient:
    """A connection to a Foxglove WebSocket server (use as a context manager).

    Attributes:
        server_info: the serverInfo message.
        channels: advertised channels by topic (the advertise message's entries).
    """

    def __init__(self, url: str, timeout: float = 10.0,
                 subprotocols: tuple[str, ...] = SUBPROTOCOLS) -> None:
        """Connect, offering the Foxglove subprotocols, and read serverInfo."""
        self._stack = contextlib.ExitStack()
        self._ws = self._stack.enter_context(connect(
            url, subprotocols=list(subprotocols), open_timeout=timeout, max_size=None))
        self.subprotocol = self._ws.subprotocol
        self.channels: dict[str, dict[str, Any]] = {}
        self._subscriptions: dict[int, dict[str, Any]] = {}
        self._schemas: dict[int, ProtobufSchema] = {}
        self.server_info = self._next_json(timeout)
        assert self.server_info['op'] == 'serverInfo', self.server_info

    def __enter__(self) -> FoxgloveClient:
        """Enter the context."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the connection."""
        self._stack.close()

    def _next_json(self, timeout: float) -> dict[str, Any]:
        while True:
            frame = self._ws.recv(timeout=timeout)
            if isinstance(frame, str):
                return json.loads(frame)

    def _handle_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg['op'] == 'advertise':
            for ch in msg['channels']:
                self.channels[ch['topic']] = ch
        elif msg['op'] == 'unadvertise':
            gone = set(msg['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}

    def wait_channels(self, topics: set[str], timeout: float) -> None:
        """Read control messages until every topic is advertised (AssertionError on timeout)."""
        end = time.monotonic() + timeout
        while not topics <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f'not advertised within {timeout:g} s: '
                                     f'{sorted(topics - set(self.channels))}')
            try:
                frame = self._ws.recv(timeout=left)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                self._handle_text(frame)

    def subscribe(self, topics: list[str]) -> None:
        """Subscribe to advertised channels (one subscription id each)."""
        subs = []
        for topic in topics:
            channel = self.channels[topic]
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = channel
            if channel['encoding'] == 'protobuf':
                self._schemas[sub_id] = ProtobufSchema(base64.b64decode(channel['schema']))
            subs.append({'id': sub_id, 'channelId': channel['id']})
        self._ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def receive(self, seconds: float, stop: threading.Event | None = None,
                into: list[Received] | None = None) -> list[Received]:
        """Collect the messages of the subscriptions for this long (wall s), or until stop.

        Each message is appended to ``into`` (a new list by default) as it arrives, so another
        thread can watch it grow; the list is returned.
        """
        out = [] if into is None else into
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0 and not (stop and stop.is_set()):
            try:
                frame = self._ws.recv(timeout=min(left, 0.1))
            except TimeoutError:
                continue
            except ConnectionClosed:
                break
            if isinstance(frame, str):
                self._handle_text(frame)
                continue
            op, sub_id, log_time = _HEADER.unpack_from(frame)
            assert op == MESSAGE_DATA, op
            channel = self._subscriptions[sub_id]
            payload = frame[_HEADER.size:]
            if channel['encoding'] == 'json':
                message = json.loads(payload)
            else:
                message = self._schemas[sub_id].decode(channel['schemaName'], payload)
            out.append(Received(channel['topic'], log_time, message))
        return out
