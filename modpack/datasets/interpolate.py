"""Values of a recorded stream between its samples: linear for positions and grippers, SLERP
for orientations (scipy's `Slerp`), and the nearest preceding sample for everything else.

Every function takes the stream's times on the common clock (`sync.stream_times`, increasing)
and its values (N x D), and returns the values at the query times. Interpolation reads the
sample after a query time; `preceding` never does, which is what an observation must use (a
deployed policy does not have the sample after the moment it looks). Query times outside the
samples take the first or the last value (no extrapolation).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from modpack.angles import wrap
from modpack.datasets import sync


def preceding(times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The latest sample at or before each query time (the first sample before it)."""
    return np.asarray(values)[sync.hold_indices(np.asarray(times, float), np.asarray(query, float))]


def increasing(times: np.ndarray, values):
    """The samples whose stamps rise past every stamp before them (a repeated stamp keeps its
    first sample; a stamp that went back, and those after it up to where the stream was, are
    dropped), so the times returned always increase."""
    times = np.asarray(times, float)
    keep = sync.increasing_mask(times)
    return times[keep], values[keep]


def linear(times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Each column interpolated linearly (positions, joint angles, grippers)."""
    times, values = increasing(times, np.asarray(values, float))
    query = np.asarray(query, float)
    if len(times) == 1:
        return np.repeat(values[:1], len(query), axis=0)
    flat = values.reshape(len(times), -1)
    out = np.stack([np.interp(query, times, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((len(query), *values.shape[1:]))


def slerp(times: np.ndarray, rotations: Rotation, query: np.ndarray) -> Rotation:
    """Rotations by SLERP (shortest arc, so a quaternion and its negative are the same)."""
    times, rotations = increasing(times, rotations)
    query = np.asarray(query, float)
    if len(times) == 1:
        return Rotation.concatenate([rotations[0]] * len(query))
    return Slerp(times, rotations)(np.clip(query, times[0], times[-1]))


# -- orientation representations ----------------------------------------------------------
def matrices_from_rot6d(v: np.ndarray) -> np.ndarray:
    """N x 6 (the first two columns of R, Zhou et al. 2019) -> N x 3 x 3, by Gram-Schmidt."""
    v = np.asarray(v, float).reshape(-1, 6)
    a, b = v[:, :3], v[:, 3:6]
    x = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b - np.sum(x * b, axis=1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=2)


def rot6d_from_matrices(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, float).reshape(-1, 3, 3)
    return np.concatenate([R[:, :, 0], R[:, :, 1]], axis=1)


def xyz_rot6d(times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """A pose as x, y, z and the 6D rotation: position linear, rotation SLERP."""
    values = np.asarray(values, float)
    xyz = linear(times, values[:, :3], query)
    rot = slerp(times, Rotation.from_matrix(matrices_from_rot6d(values[:, 3:9])), query)
    return np.concatenate([xyz, rot6d_from_matrices(rot.as_matrix())], axis=1)


def se2(times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """A planar pose x, y, yaw: position linear, heading SLERP about z (across +-pi)."""
    values = np.asarray(values, float)
    xy = linear(times, values[:, :2], query)
    yaw = slerp(times, Rotation.from_euler("z", values[:, 2:3]), query).as_euler("zyx")[:, 0]
    return np.concatenate([xy, yaw[:, None]], axis=1)


#: how a value of each action representation is interpolated (robot.action[].representation)
BY_REPRESENTATION = {"joints": linear, "gripper": linear, "pitch_yaw": linear, "xyz_rot6d": xyz_rot6d,
                     "se2": se2}


def interpolate(representation: str, times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    try:
        how = BY_REPRESENTATION[representation]
    except KeyError:
        raise ValueError(f"no interpolation for the representation '{representation}' "
                         f"(known: {', '.join(BY_REPRESENTATION)})") from None
    return how(times, values, query)


# -- the base action, relative to the base -----------------------------------------------
def relative_se2(target: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Targets (N x 3: x, y, yaw in the odometry frame) in the frame of one base pose."""
    target, ref = np.asarray(target, float), np.asarray(reference, float)
    c, s = np.cos(ref[2]), np.sin(ref[2])
    dx, dy = target[..., 0] - ref[0], target[..., 1] - ref[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(target[..., 2] - ref[2])], axis=-1)


def absolute_se2(relative: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Inverse of relative_se2: targets relative to a base pose back in the odometry frame."""
    rel, ref = np.asarray(relative, float), np.asarray(reference, float)
    c, s = np.cos(ref[2]), np.sin(ref[2])
    x = ref[0] + c * rel[..., 0] - s * rel[..., 1]
    y = ref[1] + s * rel[..., 0] + c * rel[..., 1]
    return np.stack([x, y, wrap(ref[2] + rel[..., 2])], axis=-1)
