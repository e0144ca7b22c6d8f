"""Relative localization of a target robot from a local one, with EKF and invariant EKF."""

__version__ = '0.1.0'
