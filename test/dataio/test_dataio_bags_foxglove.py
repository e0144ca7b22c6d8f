"""The shipped bags open in Foxglove: MCAP, ros2 profile, each schema a full ros2msg text.

Foxglove decodes a ROS 2 MCAP file's CDR messages from the schemas in the file (encoding
``ros2msg``: the type's definition, then each type it uses after a ``MSG: pkg/Type`` line), so
a definition missing from a schema would leave its messages unreadable there.
"""
from pathlib import Path
import re
import struct

import pytest

ROOT = Path(__file__).resolve().parents[2]
BAGS = sorted((ROOT / 'bags').glob('*/*.mcap'))
MAGIC = b'\x89MCAP0\r\n'
_HEADER, _SCHEMA, _CHANNEL = 0x01, 0x03, 0x04
#: ros2msg field types that are not messages.
PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', body, pos)
    return body[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def records(data: bytes):
    """Yield (opcode, body) of the top-level records, the summary section's included.

    In the data section the Schema and Channel records are inside the chunks; the summary
    section after Data End repeats them at the top level.
    """
    pos = len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        yield op, data[pos + 9:pos + 9 + length]
        pos += 9 + length


def used_types(definition: str) -> set[str]:
    """Return the message types the fields of a ros2msg text refer to (as pkg/Type)."""
    out = set()
    for line in definition.splitlines():
        line = line.split('#')[0].strip()
        if not line or line.startswith(('MSG:', '=')):
            continue
        kind = re.split(r'[\[<]', line.split()[0])[0]
        if kind not in PRIMITIVES:
            out.add(kind.replace('/msg/', '/'))
    return out


@pytest.mark.parametrize('bag', BAGS, ids=lambda p: p.parent.name)
def test_shipped_bag_carries_its_message_definitions(bag):
    data = bag.read_bytes()
    assert data.startswith(MAGIC) and data.endswith(MAGIC)
    schemas, channels, profile = {}, {}, None
    for op, body in records(data):
        if op == _HEADER:
            profile, _ = _string(body, 0)
        elif op == _SCHEMA:
            name, pos = _string(body, 2)
            encoding, pos = _string(body, pos)
            (n,) = struct.unpack_from('<I', body, pos)
            schemas[struct.unpack_from('<H', body)[0]] = (name, encoding,
                                                          body[pos + 4:pos + 4 + n].decode())
        elif op == _CHANNEL:
            schema_id = struct.unpack_from('<H', body, 2)[0]
            topic, pos = _string(body, 4)
            channels[topic] = (schema_id, _string(body, pos)[0])
    assert profile == 'ros2'
    if bag.parent.name == 'team':  # the team contract's topics, four robots
        names = [f'robot{k}' for k in range(1, 5)]
        pairs = [(a, b) for a in names for b in names if a != b]
        expected = ({f'/{a}/odom' for a in names} | {f'/{a}/sightings/{b}' for a, b in pairs}
                    | {f'/ground_truth/{a}/{b}' for a, b in pairs})
    else:
        expected = {'/local/odom', '/target/odom', '/range_bearing', '/relative_position',
                    '/ground_truth/relative_pose'}
    assert expected <= set(channels)
    for topic, (schema_id, encoding) in channels.items():
        assert encoding == 'cdr', topic
        name, schema_encoding, text = schemas[schema_id]
        assert schema_encoding == 'ros2msg', (topic, name)
        sections = set(re.findall(r'^MSG: (\S+)$', text, re.M))
        assert used_types(text) <= sections, (topic, name, used_types(text) - sections)
        assert 'std_msgs/Header' in sections and 'builtin_interfaces/Time' in sections
