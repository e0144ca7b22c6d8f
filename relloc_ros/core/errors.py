"""Exceptions raised by relloc_ros.

Every error the package raises on purpose derives from :class:`RellocError`, so callers can
catch the package's own failures apart from programming errors.
"""
from __future__ import annotations


class RellocError(Exception):
    """Base class of every error raised by relloc_ros."""


class ConfigError(RellocError, ValueError):
    """A configuration value is missing, malformed or out of range; the message names it."""


class MeasurementError(RellocError, ValueError):
    """A measurement cannot be used (wrong shape, non-finite, outside the model's domain)."""


class BagError(RellocError):
    """A bag cannot be read or written as asked."""
