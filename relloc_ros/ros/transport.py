"""Fast DDS transport of the nodes: their endpoints listen on UDP, not on shared memory.

Why: a node killed (SIGKILL, a crash) and started again takes the same port numbers as the
dead process, since Fast DDS picks the lowest free participant id and the dead process's UDP
ports are free again. Over Fast DDS's shared-memory transport (which the default profile and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` both enable) every peer that sent to the dead
process keeps the segment of its port (``/dev/shm/fastrtps_port<N>``) mapped and goes on
writing into it until Fast DDS's watchdog finds the dead listener. The watchdog finds it only
if the listener's thread died waiting for a message or processing one: killed between two
messages (after one is done, before it waits again or marks the next one as processing, a few
microseconds per message, longer when a loaded machine preempts the thread there), the dead
listener looks healthy for ever. The restarted process replaces the zombie segment with a new
one of the same name, but the peers keep writing into the old, deleted one: the new process
never gets their messages (inputs, acknowledgements), so for those peers it stays without
input and, as its ``ros_discovery_info`` is only sent on its subscribers' acknowledgements,
without a node name in their graph. Neither the lease duration (dropping the dead participant
does not close a peer's cached port) nor removing the stale files (the peers hold the mapping)
helps. Seen once in CI; reproduced every time by placing the SIGKILL in that window with gdb.

UDP has no such state: the kernel closes a dead process's sockets and the new process binds the
port afresh. So the nodes load :data:`PROFILE`, which leaves the shared-memory locator out of
their participant's default unicast locators: peers reach them over UDP (loopback on one host),
while they still send through shared memory to peers that listen on it. Discovery (SPDP/SEDP)
is not changed; under ``LOCALHOST`` it is on UDP anyway.
"""
from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path

#: The nodes' Fast DDS XML profile (a default participant profile).
PROFILE = Path(__file__).with_name('fastdds_profile.xml')
#: The environment variables naming a profiles file: Fast DDS 2.x (ROS 2 Jazzy), then 3.x.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def apply_fastdds_profile(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Have Fast DDS load :data:`PROFILE` in this process; return whether it will.

    Call before the process's first participant (``rclpy.init`` and the first node). Nothing is
    changed when ``RMW_IMPLEMENTATION`` names another middleware, or when the user names a
    profiles file of their own (which then decides the transports).
    """
    rmw = environ.get('RMW_IMPLEMENTATION', '')
    if rmw and not rmw.startswith('rmw_fastrtps'):
        return False
    if any(environ.get(name) for name in PROFILE_VARIABLES) or not PROFILE.is_file():
        return False
    environ[PROFILE_VARIABLES[0]] = str(PROFILE)
    return True
