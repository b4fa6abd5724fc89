"""Building blocks of the generated robot models: solid primitives, links, joints, URDF text.

Standard library only. Every link's mass is carried by its primitives (each with its own
mass, uniform density inside it); the link's CoM and inertia tensor follow from them exactly
(solid box / cylinder / sphere formulas plus the parallel-axis theorem). Collision and visual
geometry are the same primitives. All link frames are parallel to the base frame in the zero
posture; units are SI (m, kg, kg m^2, rad, rad/s, N m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def _diag(a: float, b: float, c: float) -> Mat3:
    return ((a, 0.0, 0.0), (0.0, b, 0.0), (0.0, 0.0, c))


@dataclass(frozen=True)
class Box:
    """Solid box: full edge lengths `size` [m] along x, y, z, centred at `centre` [m]."""

    size: Vec3
    centre: Vec3
    mass: float

    def inertia(self) -> Mat3:
        x, y, z = self.size
        k = self.mass / 12.0
        return _diag(k * (y * y + z * z), k * (x * x + z * z), k * (x * x + y * y))

    def geometry(self) -> str:
        return '<box size="{} {} {}"/>'.format(*map(_num, self.size))

    def rpy(self) -> Vec3:
        return (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Cylinder:
    """Solid cylinder of `radius` and full `length` [m] along the link's `axis` ("x"/"y"/"z")."""

    radius: float
    length: float
    axis: str
    centre: Vec3
    mass: float

    def inertia(self) -> Mat3:
        r, h = self.radius, self.length
        across = self.mass * (3.0 * r * r + h * h) / 12.0
        along = self.mass * r * r / 2.0
        return _diag(*(along if a == self.axis else across for a in "xyz"))

    def geometry(self) -> str:
        return f'<cylinder radius="{_num(self.radius)}" length="{_num(self.length)}"/>'

    def rpy(self) -> Vec3:
        # URDF cylinders lie along their own z: turn that z onto the requested axis.
        return {"x": (0.0, math.pi / 2, 0.0), "y": (-math.pi / 2, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}[
            self.axis
        ]


@dataclass(frozen=True)
class Sphere:
    """Solid sphere of `radius` [m]."""

    radius: float
    centre: Vec3
    mass: float

    def inertia(self) -> Mat3:
        i = 0.4 * self.mass * self.radius**2
        return _diag(i, i, i)

    def geometry(self) -> str:
        return f'<sphere radius="{_num(self.radius)}"/>'

    def rpy(self) -> Vec3:
        return (0.0, 0.0, 0.0)


Shape = Box | Cylinder | Sphere


@dataclass
class Link:
    """A rigid body. A link without shapes is a massless frame (attach it with a fixed joint)."""

    name: str
    shapes: list[Shape] = field(default_factory=list)
    material: str = "grey"

    @property
    def mass(self) -> float:
        return sum(s.mass for s in self.shapes)

    @property
    def com(self) -> Vec3:
        m = self.mass
        return tuple(sum(s.mass * s.centre[i] for s in self.shapes) / m for i in range(3))

    def inertia_about_com(self) -> Mat3:
        """Sum of the primitives' inertias, each moved to the link CoM (parallel axes)."""
        c = self.com
        total = [[0.0] * 3 for _ in range(3)]
        for s in self.shapes:
            d = [s.centre[i] - c[i] for i in range(3)]
            dd = sum(v * v for v in d)
            own = s.inertia()
            for i in range(3):
                for j in range(3):
                    total[i][j] += own[i][j] + s.mass * ((dd if i == j else 0.0) - d[i] * d[j])
        return tuple(tuple(row) for row in total)


@dataclass(frozen=True)
class Limits:
    """Joint position range [rad], velocity limit [rad/s] and effort limit [N m]."""

    lower: float
    upper: float
    velocity: float
    effort: float

    def mirrored(self) -> Limits:
        """The limits of the mirror-image joint (left <-> right) for a roll or yaw axis: a
        reflection through the sagittal plane turns a rotation about x or z into its opposite.
        Pitch joints (axis y) keep their limits."""
        return Limits(-self.upper, -self.lower, self.velocity, self.effort)


AXES: dict[str, Vec3] = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Joint:
    """A revolute joint about `axis` ("x"/"y"/"z"), or a fixed joint when `limits` is None.
    `origin` [m] is the child frame's origin in the parent frame (frames stay parallel)."""

    name: str
    parent: str
    child: str
    origin: Vec3
    axis: str | None = None
    limits: Limits | None = None


@dataclass
class Robot:
    name: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)

    def add(self, parent: str, joint_name: str, origin: Vec3, link: Link,
            axis: str | None = None, limits: Limits | None = None) -> None:
        """Attach `link` to `parent` through a new joint (fixed unless `axis` is given)."""
        assert (axis is None) == (limits is None), joint_name
        self.links.append(link)
        self.joints.append(Joint(joint_name, parent, link.name, origin, axis, limits))

    def urdf(self, generator: str, materials: dict[str, tuple[float, float, float, float]]) -> str:
        out = [
            '<?xml version="1.0"?>',
            f"<!-- Generated by {generator}: edit the generator, not this file. -->",
            f'<robot name="{self.name}">',
        ]
        for name, rgba in materials.items():
            rgba = " ".join(map(_num, rgba))
            out.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>')
        for link in self.links:
            out.extend(_link_xml(link))
        for joint in self.joints:
            out.extend(_joint_xml(joint))
        out.append("</robot>")
        return "\n".join(out) + "\n"


def _num(v: float) -> str:
    """Shortest faithful decimal of `v` (10 significant digits; no "-0")."""
    s = f"{v:.10g}"
    return "0" if s in ("0", "-0") else s


def _vec(v: Vec3) -> str:
    return " ".join(_num(x) for x in v)


def _link_xml(link: Link) -> list[str]:
    if not link.shapes:
        return [f'  <link name="{link.name}"/>']
    i = link.inertia_about_com()
    out = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{_vec(link.com)}" rpy="0 0 0"/>',
        f'      <mass value="{_num(link.mass)}"/>',
        f'      <inertia ixx="{_num(i[0][0])}" ixy="{_num(i[0][1])}" ixz="{_num(i[0][2])}" '
        f'iyy="{_num(i[1][1])}" iyz="{_num(i[1][2])}" izz="{_num(i[2][2])}"/>',
        "    </inertial>",
    ]
    for s in link.shapes:
        origin = f'<origin xyz="{_vec(s.centre)}" rpy="{_vec(s.rpy())}"/>'
        geometry = f"<geometry>{s.geometry()}</geometry>"
        out.append(f'    <visual>{origin}{geometry}<material name="{link.material}"/></visual>')
        out.append(f"    <collision>{origin}{geometry}</collision>")
    out.append("  </link>")
    return out


def _joint_xml(j: Joint) -> list[str]:
    kind = "fixed" if j.axis is None else "revolute"
    out = [
        f'  <joint name="{j.name}" type="{kind}">',
        f'    <parent link="{j.parent}"/>',
        f'    <child link="{j.child}"/>',
        f'    <origin xyz="{_vec(j.origin)}" rpy="0 0 0"/>',
    ]
    if j.axis is not None:
        lim = j.limits
        out.append(f'    <axis xyz="{_vec(AXES[j.axis])}"/>')
        out.append(
            f'    <limit lower="{_num(lim.lower)}" upper="{_num(lim.upper)}" '
            f'velocity="{_num(lim.velocity)}" effort="{_num(lim.effort)}"/>'
        )
    out.append("  </joint>")
    return out
