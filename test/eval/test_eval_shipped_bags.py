"""The shipped sample bags are what their README commands write, byte for byte per message.

Each ``Regenerate:`` command of bags/README.md is run (``relloc record-sim``, into a temporary
directory) and the new bag is compared with the shipped one message by message: topics and
types, counts, log times and serialized bytes. A change to the simulator, the conversions or
the writer that changes the bags fails here until the bags are regenerated.
"""
from __future__ import annotations

from pathlib import Path
import re
import shlex

import pytest
from relloc_ros import cli
from relloc_ros.eval.bags import BagReader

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


def _contents(path: Path) -> tuple[dict[str, tuple[str, int]], list[tuple[str, int, bytes]]]:
    with BagReader(path) as reader:
        info = reader.info()
        return info.topics, [(topic, t, bytes(data)) for topic, _, t, data in reader.raw()]


def test_readme_has_a_command_for_every_shipped_bag():
    shipped = sorted(p.name for p in BAGS.iterdir() if p.is_dir())
    assert shipped == ['non_permanent', 'permanent']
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
        assert new[2] == old[2], f'message {k} on {new[0]} at {new[1]} ns: bytes differ'


@pytest.mark.parametrize('name', sorted(COMMANDS))
def test_shipped_bag_is_small_and_as_described(name):
    files = [p for p in (BAGS / name).rglob('*') if p.is_file()]
    assert sorted(p.name for p in files) == ['metadata.yaml', f'{name}.mcap']
    size = sum(p.stat().st_size for p in files)
    assert size < MAX_BAG_BYTES, f'{name}: {size} bytes'
    with BagReader(BAGS / name) as reader:
        info = reader.info()
    assert info.message_count == 6003  # as bags/README.md says
    assert info.start_ns == 1000 * 10**9
    # rosbags' end time is one past the last log time.
    assert info.end_ns - 1 - info.start_ns == 30 * 10**9
