"""The suite's start removes Fast DDS files no process uses, and keeps those in use."""
from __future__ import annotations

import mmap

from ros_processes import remove_unused_fastdds_files


def test_files_no_process_uses_are_removed_and_those_in_use_kept(tmp_path):
    names = ['fastrtps_0123456789abcdef', 'fastrtps_0123456789abcdef_el',
             'fastrtps_port7411', 'fastrtps_port7411_el', 'sem.fastrtps_port7411_mutex',
             'fastrtps_port9411', 'sem.fastrtps_port9411_mutex', 'fastrtps_fedcba9876543210',
             'not_fastdds', 'fastrtps_port7411.bak']
    for name in names:
        (tmp_path / name).write_bytes(b'\0' * 4096)
    # a live participant: its port mapped, its segment open (their lock files and the mutex
    # are kept with them)
    with open(tmp_path / 'fastrtps_port7411', 'r+b') as port, \
            open(tmp_path / 'fastrtps_0123456789abcdef', 'rb'):
        mapped = mmap.mmap(port.fileno(), 4096)
        try:
            removed = remove_unused_fastdds_files(tmp_path)
        finally:
            mapped.close()
    assert removed == ['fastrtps_fedcba9876543210', 'fastrtps_port9411',
                       'sem.fastrtps_port9411_mutex']
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(names) - set(removed))
