"""The nodes' Fast DDS transport: their endpoints listen on UDP, on no shared-memory port.

relloc_ros.ros.transport: a peer that sent to a node through shared memory may go on writing
into the dead process's port after a crash, unheard by the restarted node; over UDP it cannot.
"""
from __future__ import annotations

import pytest
from relloc_ros.ros import transport
from ros_processes import fastdds_lock_files


def test_the_profile_is_applied_unless_another_middleware_or_profile_is_chosen():
    env: dict[str, str] = {}
    assert transport.apply_fastdds_profile(env)
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(transport.PROFILE)}
    assert transport.PROFILE.is_file()
    assert transport.apply_fastdds_profile({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'})
    for chosen in ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
                   {'FASTRTPS_DEFAULT_PROFILES_FILE': '/elsewhere.xml'},
                   {'FASTDDS_DEFAULT_PROFILES_FILE': '/elsewhere.xml'}):
        env = dict(chosen)
        assert not transport.apply_fastdds_profile(env)
        assert env == chosen


@pytest.mark.ros
def test_estimator_listens_on_no_shared_memory_port(ros_client, ros_process):
    estimator = ros_process('estimator_node', name='estimator')
    node = ros_client.node
    ros_client.spin_until(
        lambda: any(i.node_name == 'estimator_node'
                    for i in node.get_subscriptions_info_by_topic('/local/odom')),
        15.0, "the estimator's subscription")
    locks = sorted(lock.name for lock in fastdds_lock_files(estimator.pid))
    # Only the segment it sends from (fastrtps_<16 hex>_el), no port (fastrtps_port<N>_el).
    assert len(locks) == 1 and not locks[0].startswith('fastrtps_port'), locks
