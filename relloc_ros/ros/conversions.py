"""Moved: the conversions are in :mod:`relloc_ros.conversions` (pure, shared with the bag tools).

Kept only while in-flight test code still imports this path.
"""
from relloc_ros.conversions import *  # noqa: F401,F403
