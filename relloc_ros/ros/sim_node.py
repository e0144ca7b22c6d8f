"""sim_node: the core simulator published live, on the node clock.

Publishes (reliable)
    local/odom, target/odom        nav_msgs/Odometry (twist with covariance)
    range_bearing                  geometry_msgs/Vector3Stamped (range, azimuth, elevation)
    relative_position              geometry_msgs/PointStamped
    ground_truth/relative_pose     geometry_msgs/PoseStamped
    /clock                         rosgraph_msgs/Clock (only with clock_speed > 0)
Each publication takes rclpy's QoS overrides (relloc_ros.ros.params ``QOS_OVERRIDES``), e.g.
``qos_overrides./local/odom.publisher.reliability:=best_effort``; the QoS above is the default.

The whole run is simulated at start (relloc_ros.sim, seeded); a timer at the odometry rate on
the node clock then publishes every message whose time has come, stamped with the start time
plus its simulated time. With ``use_sim_time`` it follows /clock.

With ``clock_speed`` > 0 the node is the clock instead (for nodes with ``use_sim_time``, e.g. a
soak test an hour long): a wall timer advances the simulated time by one odometry period per
step, ``clock_speed`` simulated seconds per wall second, and publishes each step's messages,
then /clock at the step's time, so a subscriber's tick at that time can have them. Until
``wait_for_subscribers`` is met /clock is held at ``clock_start``, where the run then starts.
A step that falls behind is not made up (rcl skips the missed timer periods): the run slows
down rather than leap in time, and the achieved speed is logged at the end. With on_end 'hold'
the clock keeps running after the last message.

With ``mode: team`` it simulates a team instead (relloc_ros.sim.team: ``team_size`` robots
``robot1`` .. ``robotN``, each on its own circle) and publishes, paced the same way (reliable,
depth 100, QoS overrides as above), the team topics of relloc_ros.sim.team_plan (absolute, under
``/team_prefix`` when it is set)::

    /R/odom               nav_msgs/Odometry, every robot R (twist variance: process noise / dt)
    /R/sightings/S        geometry_msgs/Vector3Stamped, R's sightings of S, every pair R != S
    /ground_truth/L/T     geometry_msgs/PoseStamped, T in L's frame, every pair L != T
    /clock                as above

``wait_for_subscribers`` then counts on every odometry and sighting topic.

One team can also run across several sim_nodes (processes, or hosts): each is given the same
seed and parameters, so each simulates the same run, and ``publish_robots`` names the robots
whose topics it publishes (odometry, their sightings, the truth with them as L). With
``start_time`` (s on the node clock) they share the run's time zero: each publishes what is due
from its own start on and skips what was due before, so a robot whose node is stopped and
started again rejoins the run where it is.
"""
from __future__ import annotations

import re
import sys
import time
from typing import Any

from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio import conversions
from relloc_ros.ros.params import ParameterError, sim_parameters, with_qos_overrides
from relloc_ros.ros.run import run_node
from relloc_ros.sim import SimConfig, SimResult, simulate, VelocitySchedule
from relloc_ros.sim.team import simulate_team, TeamSimConfig, TeamSimResult
from relloc_ros.sim.team_plan import (base_frame, normalized_prefix, odometry_variance,
                                      robot_names, robots_part, team_message_plan, TeamKind,
                                      TeamTopic)
from rosgraph_msgs.msg import Clock


def schedule_from(params: dict[str, Any]) -> VelocitySchedule:
    """Build the velocity schedule the parameters name."""
    if params['scenario'] == 'custom':
        return VelocitySchedule.from_flat(params['schedule'])
    if params['scenario'] not in ('permanent', 'non_permanent'):
        raise ConfigError(f"scenario: {params['scenario']!r} is not one of 'permanent', "
                          "'non_permanent', 'custom'")
    return VelocitySchedule.by_name(params['scenario'], params['duration'])


def sim_config_from(params: dict[str, Any]) -> SimConfig:
    """Build the simulator's config from the parameters."""
    return SimConfig(duration_s=params['duration'], odom_rate_hz=params['odom_rate'],
                     sighting_rate_hz=params['sighting_rate'],
                     process_noise=params['process_noise'],
                     position_noise=params['position_noise'],
                     range_bearing_noise=params['range_bearing_noise'],
                     local_odom_noise=params['local_odom_noise'],
                     target_odom_noise=params['target_odom_noise'],
                     initial_state=params['initial_state'])


#: Team mode: the TeamSimConfig field each parameter sets.
TEAM_FIELDS = {'team_size': 'robots', 'duration': 'duration_s', 'odom_rate': 'odom_rate_hz',
               'sighting_rate': 'sighting_rate_hz', 'field_of_view': 'field_of_view',
               'max_range': 'max_range', 'miss_probability': 'miss_probability',
               'range_bearing_noise': 'range_bearing_noise', 'process_noise': 'process_noise'}


def team_config_from(params: dict[str, Any]) -> TeamSimConfig:
    """Build the team simulator's config from the parameters (``TEAM_FIELDS``).

    Raises:
        ConfigError: a bad value or combination; the message names the parameters.
    """
    values = {field: tuple(params[name]) if isinstance(params[name], list) else params[name]
              for name, field in TEAM_FIELDS.items()}
    try:
        normalized_prefix(params['team_prefix'])
        return TeamSimConfig(**values)
    except ConfigError as err:
        message = str(err)
        for name, field in (*TEAM_FIELDS.items(), ('team_prefix', 'team_prefix')):
            message = re.sub(rf'\b{field}\b', f"'{name}'", message)
        raise ConfigError(message) from err


_LOCAL, _TARGET, _RB, _POS, _TRUTH = range(5)
#: Message type of each kind of team topic.
_TEAM_TYPES = {TeamKind.ODOM: Odometry, TeamKind.SIGHTING: Vector3Stamped,
               TeamKind.TRUTH: PoseStamped}


def published_robots(names: tuple[str, ...] | list[str], team_size: int) -> tuple[int, ...]:
    """Return the indices of the robots ``publish_robots`` names (every robot if none).

    Raises:
        ParameterError: a name not in the team, or one given twice.
    """
    team = robot_names(team_size)
    if not names:
        return tuple(range(team_size))
    unknown = [n for n in names if n not in team]
    if unknown or len(set(names)) != len(names):
        raise ParameterError(f"parameter 'publish_robots': {list(names)} "
                             + (f'names {unknown}, not in the team {list(team)}' if unknown
                                else 'names a robot twice'))
    return tuple(sorted(team.index(n) for n in names))


def message_plan(sim: SimResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Order every message of a run by stamp: (ns since the run's start, kinds, row indices)."""
    parts = [(sim.local_odom.stamps_ns, _LOCAL), (sim.target_odom.stamps_ns, _TARGET),
             (sim.sighting_stamps_ns, _RB), (sim.sighting_stamps_ns, _POS),
             (sim.truth_stamps_ns, _TRUTH)]
    stamps = np.concatenate([s for s, _ in parts]) - sim.config.start_ns
    kinds = np.concatenate([np.full(s.size, k) for s, k in parts])
    rows = np.concatenate([np.arange(s.size) for s, _ in parts])
    order = np.argsort(stamps, kind='stable')
    return stamps[order], kinds[order], rows[order]


class SimNode(Node):
    """Publishes a simulated run, of a pair or of a team, as it happens on the node clock."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, simulate the run, create publishers and the timer.

        Raises:
            ParameterError: a parameter is invalid (the message names it).
        """
        super().__init__('sim_node', **kwargs)
        p = sim_parameters(self)
        for name, allowed in (('on_end', ('stop', 'hold')), ('mode', ('pair', 'team'))):
            if p[name] not in allowed:
                raise ParameterError(f"parameter '{name}': {p[name]!r} is not one of "
                                     + ', '.join(repr(a) for a in allowed))
        self.sim: SimResult | None = None
        self.team: TeamSimResult | None = None
        rng = np.random.default_rng(p['seed'])
        try:
            if p['mode'] == 'team':
                self.team = simulate_team(team_config_from(p), rng)
            else:
                self.sim = simulate(schedule_from(p), sim_config_from(p), rng)
        except ConfigError as err:
            raise ParameterError(f'parameter {err}') from err
        clock_speed = float(p['clock_speed'])
        if clock_speed > 0.0 and self.get_parameter('use_sim_time').value:
            raise ParameterError("parameter 'clock_speed': > 0 makes this node the clock; "
                                 'use_sim_time must then be false')
        if clock_speed > 0.0 and p['start_time'] > 0.0:
            raise ParameterError("parameter 'start_time': > 0 needs clock_speed 0 (a node "
                                 'that is the clock starts the run itself)')
        if p['publish_robots'] and p['mode'] != 'team':
            raise ParameterError("parameter 'publish_robots': team mode only (mode: team)")
        self._p = p
        self._next = 0
        self._t0: int | None = None
        self.finished = False
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._clock_pub = None
        if clock_speed > 0.0:
            self._clock_pub = with_qos_overrides(self, self.create_publisher, Clock, '/clock',
                                                 qos)
            self._clock_ns = int(round(p['clock_start'] * 1e9))
            self._step_ns = int(round(1e9 / p['odom_rate']))
            self._wall0 = 0.0
        # Each message k goes to self._pubs[self._slots[k]], built from row self._rows[k].
        if self.team is not None:
            plan = robots_part(team_message_plan(self.team, p['team_prefix']),
                               published_robots(p['publish_robots'], p['team_size']))
            self._stamps, self._slots, self._rows = plan.stamps_ns, plan.topic, plan.row
            self._topics: tuple[TeamTopic, ...] = plan.topics
            self._pubs = [with_qos_overrides(self, self.create_publisher, _TEAM_TYPES[t.kind],
                                             t.name, qos) for t in plan.topics]
            # the inputs of a team's estimators: every odometry and sighting topic
            self._gate = [pub for pub, t in zip(self._pubs, plan.topics)
                          if t.kind != TeamKind.TRUTH]
            self._relative = {(t.robot, t.other): self.team.relative(t.robot, t.other)
                              for t in plan.topics if t.kind == TeamKind.TRUTH}
            self._odom_variance = odometry_variance(self.team.config)
            self._child_frames = [base_frame(r) for r in robot_names(p['team_size'])]
            prefix = normalized_prefix(p['team_prefix'])
            what = f"a team of {p['team_size']}" + (f' under /{prefix}' if prefix else '')
            if p['publish_robots']:
                what += f" (publishing {', '.join(p['publish_robots'])})"
        else:
            assert self.sim is not None
            self._stamps, self._slots, self._rows = message_plan(self.sim)
            self._pubs = [with_qos_overrides(self, self.create_publisher, msg_type, topic, qos)
                          for msg_type, topic in (
                              (Odometry, 'local/odom'), (Odometry, 'target/odom'),
                              (Vector3Stamped, 'range_bearing'),
                              (PointStamped, 'relative_position'),
                              (PoseStamped, 'ground_truth/relative_pose'))]
            self._gate = [self._pubs[_LOCAL]]
            what = p['scenario']
        if self._clock_pub is None:
            self._timer = self.create_timer(1.0 / p['odom_rate'], self._on_tick)
        else:
            self._timer = self.create_timer(1.0 / (p['odom_rate'] * clock_speed),
                                            self._on_clock_step)
        self.get_logger().info(f"simulating {what} for {p['duration']:g} s "
                               f"(seed {p['seed']}), {self._stamps.size} messages"
                               + (f', publishing /clock at {clock_speed:g}x from '
                                  f"{p['clock_start']:g} s" if self._clock_pub else ''))

    @property
    def stop_at_end(self) -> bool:
        """Whether the node exits when the run is over (on_end: stop)."""
        return bool(self._p['on_end'] == 'stop')

    def _message(self, slot: int, row: int, t_ns: int) -> Any:
        """Build message ``row`` of the publisher in ``slot`` (pair mode: the kind)."""
        if self.team is not None:
            return self._team_message(self._topics[slot], row, t_ns)
        p, sim = self._p, self.sim
        assert sim is not None
        if slot in (_LOCAL, _TARGET):
            odom = sim.local_odom if slot == _LOCAL else sim.target_odom
            child = p['local_frame'] if slot == _LOCAL else p['target_frame']
            return conversions.odometry(t_ns, odom.twist[row], odom.variance, p['odom_frame'],
                                        child)
        if slot == _RB:
            return conversions.range_bearing_msg(t_ns, sim.range_bearing[row], p['local_frame'])
        if slot == _POS:
            return conversions.relative_position_msg(t_ns, sim.position[row], p['local_frame'])
        return conversions.pose_stamped(t_ns, sim.truth[row], p['local_frame'])

    def _team_message(self, topic: TeamTopic, row: int, t_ns: int) -> Any:
        team = self.team
        assert team is not None
        if topic.kind == TeamKind.ODOM:
            return conversions.odometry(t_ns, team.odometry[topic.robot, row],
                                        self._odom_variance, topic.frame_id,
                                        self._child_frames[topic.robot])
        if topic.kind == TeamKind.SIGHTING:
            return conversions.range_bearing_msg(t_ns, team.z[row], topic.frame_id)
        return conversions.pose_stamped(t_ns, self._relative[(topic.robot, topic.other)][row],
                                        topic.frame_id)

    def _on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return  # sim time before the first /clock message
        if self._t0 is None:
            if self._p['start_time'] > 0.0:
                self._join(now, int(round(self._p['start_time'] * 1e9)))
            elif not self._subscribed():
                return
            else:
                self._t0 = now
        self._publish_due(now - self._t0)
        if self.finished:
            self._timer.cancel()

    def _on_clock_step(self) -> None:
        assert self._clock_pub is not None
        if self._t0 is None:
            if self._subscribed():
                self._t0 = self._clock_ns
                self._wall0 = time.monotonic()
        elif not self.finished or not self.stop_at_end:
            self._clock_ns += self._step_ns
        if self._t0 is not None:
            self._publish_due(self._clock_ns - self._t0)
        self._clock_pub.publish(conversions.clock_msg(self._clock_ns))

    def _join(self, now: int, t0: int) -> None:
        """Take the shared time zero; skip the messages due before now (start_time given)."""
        self._t0 = t0
        skipped = int(np.searchsorted(self._stamps, now - t0, side='right'))
        if skipped:
            self._next = skipped
            self.get_logger().info(f'joining the run at {(now - t0) * 1e-9:.3f} s: {skipped} '
                                   'messages due before this node started skipped')

    def _subscribed(self) -> bool:
        wanted = self._p['wait_for_subscribers']
        return all(pub.get_subscription_count() >= wanted for pub in self._gate)

    def _publish_due(self, elapsed: int) -> None:
        """Publish every message stamped up to ``elapsed`` ns into the run."""
        assert self._t0 is not None
        n = self._stamps.size
        while self._next < n and self._stamps[self._next] <= elapsed:
            k = self._next
            slot = int(self._slots[k])
            self._pubs[slot].publish(self._message(slot, int(self._rows[k]),
                                                   self._t0 + int(self._stamps[k])))
            self._next += 1
        if self._next >= n and not self.finished:
            self.finished = True
            speed = ''
            if self._clock_pub is not None:
                wall = time.monotonic() - self._wall0
                speed = (f"; {self._p['duration']:g} s simulated in {wall:.1f} s wall, speed "
                         f"{self._p['duration'] / max(wall, 1e-9):.2f}x")
            self.get_logger().info(f'run finished ({n} messages){speed}; on_end: '
                                   f"{self._p['on_end']}")


def main(args: list[str] | None = None) -> int:
    """Run the simulator node; exit 0 at the end of the run (on_end stop), 1 on bad params."""
    return run_node('sim_node', SimNode, args, done=lambda n: n.finished and n.stop_at_end)


if __name__ == '__main__':
    sys.exit(main())
