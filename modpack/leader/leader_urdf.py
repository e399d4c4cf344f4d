"""Build the leader arm's URDF (with yourdfpy) from the follower's chain and a servo choice.

Kinematics are the follower's: the same links, joints, order, axes and origins (translations
times `scale`) and joint limits. What changes is the mass model, which describes what is
actually built:

* body k (the child link of revolute joint k, or the root link for k = 0) is a printed beam
  from its own joint to the next revolute joint (or to the tip), of square cross-section
  `link_width` and length `distance + link_width`, so that it also encloses both joints;
* the case of the servo of joint k+1 is fixed to body k, centred on joint k+1's origin with its
  shaft (the catalog's D dimension) along the joint axis; the horn turns body k+1;
* the gripper-trigger servo sits on the last body at the tip frame.

Links reached by fixed joints stay as massless frames (the tip frame keeps its name), so
`ee_frame` resolves on the leader as on the follower. Visuals are plain boxes: no meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import yourdfpy
from lxml import etree

from modpack.leader.catalog import Servo
from modpack.leader.chain import FollowerChain
from modpack.leader.inertia import frame_with_axis, placed, printed_box, solid_box

_PRINTED = yourdfpy.Material(name="printed", color=yourdfpy.Color(rgba=np.array([0.95, 0.55, 0.15, 1.0])))
_SERVO = yourdfpy.Material(name="servo", color=yourdfpy.Color(rgba=np.array([0.12, 0.12, 0.12, 1.0])))


@dataclass(frozen=True)
class PrintSettings:
    material: str
    density: float  # kg/m^3
    infill: float  # fraction
    wall: float  # m, wall_count x line_width
    link_width: float  # m


@dataclass(frozen=True)
class Part:
    body: str  # link carrying it
    label: str  # "printed link", "<servo> (drives <joint>)" or "<servo> (gripper trigger)"
    mass: float  # kg


@dataclass(frozen=True)
class LeaderBuild:
    text: str  # the URDF
    parts: tuple[Part, ...]
    body_links: tuple[str, ...]  # root link, then the child link of each revolute joint

    @property
    def total_mass(self) -> float:
        return float(sum(p.mass for p in self.parts))


@dataclass
class _Body:
    link: str
    end: np.ndarray  # 4x4: next revolute joint (or the tip) in this body's frame
    inertia: pin.Inertia
    visuals: list


def build_leader_urdf(
    chain: FollowerChain,
    robot_name: str,
    scale: float,
    lower: np.ndarray,
    upper: np.ndarray,
    servos: list[Servo],
    efforts: list[float],
    gripper: Servo | None,
    printing: PrintSettings,
    header: str,
) -> LeaderBuild:
    """The leader URDF text and its parts list. `lower`, `upper`, `servos` and `efforts` are
    per revolute joint of the chain, in order."""
    origins = [_scaled(j.origin, scale) for j in chain.joints]
    bodies = _bodies(chain, origins)
    parts: list[Part] = []

    for body in bodies:
        _add_printed_beam(body, printing, parts)
    revolute = [(i, j) for i, j in enumerate(chain.joints) if j.type == "revolute"]
    for k, ((i, joint), servo) in enumerate(zip(revolute, servos)):
        holder = bodies[k]  # the servo of revolute joint k+1 (1-based) sits on body k
        pose = holder.end
        axis = pose[:3, :3] @ joint.axis
        _add_servo(holder, servo, pose[:3, 3], frame_with_axis(2, axis), f"{servo.name} (drives {joint.name})",
                   f"servo_{joint.name}", parts)
    if gripper is not None:
        tip = bodies[-1]
        _add_servo(tip, gripper, tip.end[:3, 3], np.eye(3), f"{gripper.name} (gripper trigger)", "servo_gripper",
                   parts)

    by_link = {b.link: b for b in bodies}
    links = []
    for link_name in chain.links:
        body = by_link.get(link_name)
        if body is None:
            links.append(yourdfpy.Link(name=link_name))
            continue
        inertia = body.inertia
        links.append(yourdfpy.Link(
            name=link_name,
            inertial=yourdfpy.Inertial(origin=_translation(inertia.lever), mass=float(inertia.mass),
                                       inertia=np.array(inertia.inertia)),
            visuals=body.visuals,
        ))

    joints = []
    k = 0
    for joint, origin in zip(chain.joints, origins):
        if joint.type == "fixed":
            joints.append(yourdfpy.Joint(name=joint.name, type="fixed", parent=joint.parent, child=joint.child,
                                         origin=origin))
            continue
        joints.append(yourdfpy.Joint(
            name=joint.name, type="revolute", parent=joint.parent, child=joint.child, origin=origin,
            axis=joint.axis.copy(),
            limit=yourdfpy.Limit(effort=float(efforts[k]), velocity=float(joint.velocity),
                                 lower=float(lower[k]), upper=float(upper[k])),
        ))
        k += 1

    robot = yourdfpy.Robot(name=robot_name, links=links, joints=joints, materials=[_PRINTED, _SERVO])
    urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, build_collision_scene_graph=False,
                         load_meshes=False, load_collision_meshes=False)
    tree = urdf.write_xml()
    _round_numbers(tree)
    tree.getroot().addprevious(etree.Comment(f" {header} "))
    text = etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode("utf-8")
    return LeaderBuild(text=text, parts=tuple(parts), body_links=tuple(b.link for b in bodies))


SIGNIFICANT_DIGITS = 13


def _round_numbers(tree) -> None:
    """Every number in the URDF to 13 significant digits (1e-13 relative; joint origins stay
    well inside the 1e-9 the tests hold the kinematics to). The last bits of a float differ
    between CPUs (numpy picks its SIMD kernels for arctan2 and norms at run time), and the
    committed leader arms must come out the same wherever they are generated."""
    for element in tree.getroot().iter():
        for name, value in element.attrib.items():
            words = value.split()
            try:
                numbers = [float(w) for w in words]
            except ValueError:
                continue
            if numbers:
                element.set(name, " ".join(repr(float(f"{x:.{SIGNIFICANT_DIGITS}g}") + 0.0) for x in numbers))


def _scaled(origin: np.ndarray, scale: float) -> np.ndarray:
    out = np.array(origin, float)
    out[:3, 3] *= scale
    return out


def _translation(xyz) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = np.asarray(xyz, float)
    return out


def _bodies(chain: FollowerChain, origins: list[np.ndarray]) -> list[_Body]:
    """One body per rigid segment: the root, then the child link of each revolute joint.
    Fixed joints fold into the body they hang from."""
    bodies = []
    link, pose = chain.root, np.eye(4)
    for joint, origin in zip(chain.joints, origins):
        pose = pose @ origin
        if joint.type == "revolute":
            bodies.append(_Body(link, pose, pin.Inertia.Zero(), []))
            link, pose = joint.child, np.eye(4)
    bodies.append(_Body(link, pose, pin.Inertia.Zero(), []))
    return bodies


def _add_printed_beam(body: _Body, printing: PrintSettings, parts: list[Part]) -> None:
    end = body.end[:3, 3]
    length = float(np.linalg.norm(end))
    width = printing.link_width
    size = np.array([length + width, width, width])
    rotation = frame_with_axis(0, end) if length > 1e-9 else np.eye(3)
    mass, inertia = printed_box(size, printing.density, printing.infill, printing.wall)
    centre = end / 2.0
    body.inertia = body.inertia + placed(mass, inertia, rotation, centre)
    body.visuals.append(_box_visual(f"{body.link}_printed", size, rotation, centre, _PRINTED))
    parts.append(Part(body.link, "printed link", mass))


def _add_servo(body: _Body, servo: Servo, centre, rotation: np.ndarray, label: str, visual: str,
               parts: list[Part]) -> None:
    size = np.array(servo.dimensions)
    body.inertia = body.inertia + placed(servo.mass, solid_box(size, servo.mass), rotation, centre)
    body.visuals.append(_box_visual(visual, size, rotation, centre, _SERVO))
    parts.append(Part(body.link, label, servo.mass))


def _box_visual(name: str, size, rotation: np.ndarray, centre, material: yourdfpy.Material) -> yourdfpy.Visual:
    origin = np.eye(4)
    origin[:3, :3] = rotation
    origin[:3, 3] = centre
    return yourdfpy.Visual(name=name, origin=origin, geometry=yourdfpy.Geometry(box=yourdfpy.Box(size=size)),
                           material=yourdfpy.Material(name=material.name))
