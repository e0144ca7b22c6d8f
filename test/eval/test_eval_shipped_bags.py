"""The shipped sample bags are what their README commands write, message by message.

Each ``Regenerate:`` command of bags/README.md is run (``relloc record-sim``, into a temporary
directory) and the new bag is compared with the shipped one message by message: topics and
types, counts, log times and serialized bytes. A change to the simulator, the conversions or
the writer that changes the bags fails here until the bags are regenerated.

The bytes must be equal but for doubles that differ in their last bits (:func:`_same_bytes`):
numpy picks its vectorized trigonometry by CPU, and on one machine (AMD EPYC without AVX-512)
33 of the 6003 messages of a regenerated bag had an azimuth 4.4e-16 to 8.9e-16 rad from the
shipped one's (the last bits of an angle near pi, as the wrap leaves them), with every other
byte equal.
"""
from __future__ import annotations

from pathlib import Path
import re
import shlex

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.dataio.bags import BagReader

ROOT = Path(__file__).resolve().parents[2]
BAGS = ROOT / 'bags'
#: Largest size of a shipped bag (bytes): they live in git.
MAX_BAG_BYTES = 5 * 1024 * 1024


def _readme_commands() -> dict[str, list[str]]:
    """Map each bag name to its regeneration command's arguments (after ``relloc``)."""
    text = (BAGS / 'README.md').read_text()
    commands = {}
    for line in re.findall(r'Regenerate: `relloc ([^`]+)`', text):
        argv = shlex.split(line)
        assert argv[0] == 'record-sim', line
        commands[Path(argv[1]).name] = argv
    return commands


COMMANDS = _readme_commands()
#: Most units in the last place by which a double of a regenerated message may differ (the
#: largest seen: 8, an azimuth of -0.39 rad off by 4.4e-16, a last bit of the wrap near pi).
MAX_ULPS = 16


def _same_bytes(new: bytes, old: bytes) -> bool:
    """Whether two CDR messages are equal but for doubles in their last bits (MAX_ULPS).

    After the 4-byte encapsulation header the CDR payload aligns doubles to 8 bytes: each
    8-byte word that differs must decode in both to normal finite doubles that close (a
    differing integer, stamp, string or length does not: small integers decode to subnormal
    doubles, and a stamp's seconds sit in the mantissa's low bits, far from its last ones).
    """
    if new == old:
        return True
    if len(new) != len(old) or new[:4] != old[:4]:
        return False
    body = (len(new) - 4) // 8 * 8
    if new[4 + body:] != old[4 + body:]:
        return False
    a = np.frombuffer(new, dtype='<f8', count=body // 8, offset=4)
    b = np.frombuffer(old, dtype='<f8', count=body // 8, offset=4)
    differ = a.view(np.uint64) != b.view(np.uint64)
    a, b = a[differ], b[differ]
    top = np.maximum(np.abs(a), np.abs(b))
    normal = np.isfinite(top) & (np.minimum(np.abs(a), np.abs(b)) >= np.finfo(np.float64).tiny)
    return bool(np.all(normal) and np.all(np.abs(a - b) <= MAX_ULPS * np.spacing(top)))


def test_same_bytes_allows_only_doubles_a_few_ulps_apart():
    header = b'\x00\x01\x00\x00' + (5).to_bytes(8, 'little')
    value = np.array([3.2209166, 2.1358194], dtype='<f8')
    close = value.copy()
    for _ in range(MAX_ULPS):
        close[1] = np.nextafter(close[1], 10.0)
    assert _same_bytes(header + value.tobytes(), header + close.tobytes())
    far = value.copy()
    far[1] += 1e-12
    assert not _same_bytes(header + value.tobytes(), header + far.tobytes())
    far = close.copy()
    far[1] = np.nextafter(far[1], 10.0)
    assert not _same_bytes(header + value.tobytes(), header + far.tobytes())
    other_int = b'\x00\x01\x00\x00' + (6).to_bytes(8, 'little')
    assert not _same_bytes(header + value.tobytes(), other_int + value.tobytes())
    assert not _same_bytes(header + value.tobytes(), header + value.tobytes()[:-1])


def _contents(path: Path) -> tuple[dict[str, tuple[str, int]], list[tuple[str, int, bytes]]]:
    with BagReader(path) as reader:
        info = reader.info()
        return info.topics, [(topic, t, bytes(data)) for topic, _, t, data in reader.raw()]


def test_readme_has_a_command_for_every_shipped_bag():
    shipped = sorted(p.name for p in BAGS.iterdir() if p.is_dir())
    assert shipped == ['non_permanent', 'permanent', 'team']
    assert sorted(COMMANDS) == shipped


@pytest.mark.parametrize('name', sorted(COMMANDS))
def test_regenerated_bag_equals_the_shipped_one(name, tmp_path, capsys):
    argv = COMMANDS[name]
    assert argv[1] == f'bags/{name}'
    out = tmp_path / name
    assert cli.main([argv[0], str(out), *argv[2:]]) == 0
    assert f'wrote {out}' in capsys.readouterr().out
    topics, messages = _contents(out)
    shipped_topics, shipped = _contents(BAGS / name)
    assert topics == shipped_topics
    assert len(messages) == len(shipped)
    for k, (new, old) in enumerate(zip(messages, shipped)):
        # Compare the fields apart so that a failure says which one differs.
        assert new[:2] == old[:2], f'message {k}: (topic, log time) {new[:2]} != {old[:2]}'
        assert _same_bytes(new[2], old[2]), \
            f'message {k} on {new[0]} at {new[1]} ns: bytes differ'


#: Per shipped bag, as bags/README.md says: (messages, seconds from the first to the last).
DESCRIBED = {'permanent': (6003, 30), 'non_permanent': (6003, 30), 'team': (9173, 40)}


@pytest.mark.parametrize('name', sorted(COMMANDS))
def test_shipped_bag_is_small_and_as_described(name):
    files = [p for p in (BAGS / name).rglob('*') if p.is_file()]
    assert sorted(p.name for p in files) == ['metadata.yaml', f'{name}.mcap']
    size = sum(p.stat().st_size for p in files)
    assert size < MAX_BAG_BYTES, f'{name}: {size} bytes'
    with BagReader(BAGS / name) as reader:
        info = reader.info()
    messages, seconds = DESCRIBED[name]
    assert info.message_count == messages
    assert f'{seconds} s, {messages} messages' in (BAGS / 'README.md').read_text()
    assert info.start_ns == 1000 * 10**9
    # rosbags' end time is one past the last log time.
    assert info.end_ns - 1 - info.start_ns == seconds * 10**9


def test_the_team_bag_is_a_team_of_four():
    from relloc_ros.dataio.teambag import is_team_bag, read_team_bag
    assert is_team_bag(BAGS / 'team')
    assert not is_team_bag(BAGS / 'permanent')
    rec = read_team_bag(BAGS / 'team')
    names = ('robot1', 'robot2', 'robot3', 'robot4')
    assert rec.names == names
    pairs = [(a, b) for a in names for b in names if a != b]
    assert list(rec.sightings) == list(rec.truth) == pairs
    assert sum(len(s) for s in rec.sightings.values()) == 1157
    assert min(len(s) for s in rec.sightings.values()) >= 13
    assert {len(s) for s in rec.odometry.values()} == {801}  # 20 Hz for 40 s
    assert {len(s) for s in rec.truth.values()} == {401}  # 10 Hz
