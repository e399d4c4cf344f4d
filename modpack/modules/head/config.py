"""Config schema of the head module (`conf/modules/head.yaml`, reachable as cfg.modules.head)."""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

NAME = "head"


@dataclass
class HeadModuleConfig:
    rate_hz: float = 60.0  # Hz, neck target publication; [10, 500]
    timeout: float = 0.1  # s, no headset pose for this long and the neck holds; (0, 2]
    reengage_after: float = 0.5  # s, a gap in the pose stream longer than this re-references the head at the neck's hold (the headset taken off, a reconnect); a shorter gap keeps the reference and the neck picks up where the head is now; 0 re-references after every hold; [0, 60]
    max_head_speed: float = 2.0  # m/s, the tracked head moving faster than this between two poses is a tracking jump (a recentre, a relocalisation): the neck engages again where it is; (0, 50]
    max_head_turn_rate: float = 15.0  # rad/s, as max_head_speed for turning (a fast head turn peaks near 6 rad/s); (0, 200]
    headset_ip: Optional[str] = None  # Vision Pro address running the Tracking Streamer app (gRPC port 12345, fixed by the app); no default: operator=hardware needs it, operator=scripted serves a fake headset on loopback
    basis: List[List[float]] = field(default_factory=lambda: [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # B in SO(3): avp-stream head frame (x right, y forward, z up) to camera frame (x forward, y left, z up)
    solver: Optional[str] = None  # neck solver: pitch_yaw | xyz_rot6d; null takes the representation of the robot's head action segment
    ik_damping: float = 1e-3  # m, damped-least-squares lambda of the neck IK; (0, 1]
    ik_max_iterations: int = 30  # IK iterations per solve (one solve a tick); [1, 500]
    ik_rotation_weight: float = 1.0  # m/rad, weight of 1 rad of orientation error against 1 m of position error in the IK; (0, 10]
    reach_tolerance: float = 0.001  # m, a solution farther than this from its target counts as clamped; (0, 0.1]
    reach_tolerance_deg: float = 0.5  # deg, as reach_tolerance for orientation; (0, 10]
    reconnect_interval: float = 0.5  # s, wait between attempts to (re)connect to the headset; [0.05, 10]
    stream_video: bool = True  # stream the head camera back to the headset
    video_cameras: Optional[List[str]] = None  # cameras streamed to the headset; null: the robot's cameras mounted on its head group (two: side-by-side stereo, left first as listed in the robot config)
    video_port: int = 9999  # TCP port of avp-stream's WebRTC signalling server; 0 picks a free one (operator=scripted always does); [0, 65535]
    scripted_rate_hz: float = 90.0  # Hz, head poses the scripted headset streams with operator=scripted; [1, 500]
    scripted_recording: Optional[str] = None  # a Tracking Streamer recording (tracking.jsonl, `headMatrix` per line) the scripted headset replays in a loop; null: scripted head motion
    scripted_receive_video: bool = True  # the scripted headset also receives the video over WebRTC, as the app does


SCHEMA = HeadModuleConfig


def basis_problem(basis) -> Optional[str]:
    """Why B cannot be the head basis (a rotation: B B^T = I, det +1), or None."""
    B = np.asarray(basis, float)
    if B.shape != (3, 3) or not np.all(np.isfinite(B)):
        return f"modules.head.basis must be a 3x3 matrix of finite numbers, got shape {B.shape}"
    if not np.allclose(B @ B.T, np.eye(3), atol=1e-6) or np.linalg.det(B) < 0:
        return "modules.head.basis is not a rotation (needs B B^T = I and det(B) = +1)"
    return None


def validate(head_cfg) -> None:
    """Compose-time hook (modpack/config/validate.py): the basis B must be a rotation (every
    number's documented range is checked by modpack.config.ranges)."""
    problem = basis_problem(head_cfg.basis) or address_problem(head_cfg.headset_ip)
    if problem:
        raise ValueError(problem)


_HOST_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")


def address_problem(address: Optional[str]) -> Optional[str]:
    """Why `address` cannot be the headset's (an IPv4/IPv6 address or a host name), or None.
    Digits and dots alone are an IPv4 address and must be a whole one: 1.2.3 is refused."""
    if address is None:
        return None
    text = str(address).strip()
    try:
        ipaddress.ip_address(text)
        return None
    except ValueError:
        pass
    why = ("modules.head.headset_ip: '{}' is not an IP address or host name "
           "(the address the Tracking Streamer app shows, e.g. 192.168.1.30)").format(address)
    if not text or re.fullmatch(r"[0-9.]+", text) or ":" in text or len(text) > 253:
        return why
    if not all(_HOST_LABEL.fullmatch(label) for label in text.rstrip(".").split(".")):
        return why
    return None
