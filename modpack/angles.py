"""Angles: one wrap for every module that compares or integrates headings and joint angles."""

from __future__ import annotations

import numpy as np


def wrap(angle):
    """`angle` (rad, a float or an array) wrapped into [-pi, pi): the short way round.
    A float in gives a float out; an array in gives an array of the same shape."""
    wrapped = (np.asarray(angle, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped
