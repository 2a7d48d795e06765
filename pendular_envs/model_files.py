"""Reading URDF and MJCF robot files into one plain description (:class:`FileModel`).

A model file is untrusted input: it is parsed with the standard library's expat after a
first pass that refuses any document type or entity declaration (no entity expansion, no
external resources), then read element by element.  Both formats come out as the same
:class:`FileModel`: links with their inertial (mass, centre of mass and inertia in the
link's frame) and joints with their fixed placement in the parent link (``xyz`` and a
rotation) and their axis in the child's frame, so that URDF's and MuJoCo's conventions are
translated once, here, and :mod:`pendular_envs.importers` builds a robot from either.

Supported: serial chains and trees of revolute / continuous / prismatic joints (MJCF
``hinge`` / ``slide``), fixed joints (MJCF: a body without a joint), joint limits, effort
limits (MJCF: a gear-1 ``motor``'s ``ctrlrange`` or the joint's ``actuatorfrcrange``) and
viscous damping.  Refused, with a :class:`ModelFileError` naming the element: malformed
XML, DTD / entity declarations, closed loops (a link with two parents, MJCF equality
constraints), floating or planar bases and joints, mimic joints, unknown joint types,
missing inertials, joint friction, and MJCF features that would change the inertias or
joints behind our back (default classes, includes, inertia from geoms).
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import dynamics

#: joint kinds of a :class:`FileJoint`
KINDS = ("hinge", "slide", "fixed")


class ModelFileError(ValueError):
    """A robot file that cannot be read, or that describes something not supported."""


@dataclass(frozen=True)
class FileLink:
    """A link's inertial, in the link's own frame."""

    name: str
    mass: float
    com: np.ndarray
    """(3,) centre of mass [m]."""
    inertia: np.ndarray
    """(3, 3) inertia about the centre of mass, link axes [kg m^2]."""


@dataclass(frozen=True)
class FileJoint:
    """A joint: the child link's frame is the parent's moved by ``xyz``, turned by ``rotation``,
    then turned (hinge) or moved (slide) along ``axis`` by the coordinate."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    """(3,) the joint's origin in the parent link's frame [m]."""
    rotation: np.ndarray
    """(3, 3) the child's axes at q = 0 in the parent's."""
    axis: np.ndarray
    """(3,) unit axis in the child's frame."""
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    damping: float = 0.0


@dataclass(frozen=True)
class FileModel:
    """A robot file's links and joints (joints in the file's order)."""

    name: str
    links: dict[str, FileLink]
    joints: tuple[FileJoint, ...]
    root: str
    gravity: float = 9.81
    source: str = ""


def parse_xml(text: str | bytes, source: str) -> ET.Element:
    """The root element of ``text``; ``ModelFileError`` for malformed XML or any DTD / entity."""

    def refuse(*args: object) -> None:
        raise ModelFileError(f"{source}: DTD and entity declarations are not allowed in a robot file")

    data = text.encode() if isinstance(text, str) else text
    guard = xml.parsers.expat.ParserCreate()
    guard.StartDoctypeDeclHandler = refuse
    guard.EntityDeclHandler = refuse
    guard.UnparsedEntityDeclHandler = refuse
    guard.ExternalEntityRefHandler = refuse  # type: ignore[assignment]
    try:
        guard.Parse(data, True)
        return ET.fromstring(data)
    except (xml.parsers.expat.ExpatError, ET.ParseError) as exc:
        raise ModelFileError(f"{source}: malformed XML: {exc}") from None


def read_bytes(path: Path) -> bytes:
    """The content of the robot file ``path``; a one-line :class:`ModelFileError` naming it where
    it cannot be read."""
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read robot file {str(path)!r}: {exc.strerror}") from None


def read(path: str | Path, data: bytes | None = None) -> tuple[ET.Element, str]:
    """The root element of the file ``path`` and its name; ``data``: the file's content, already
    read (and checked, :mod:`pendular_envs.robot_files`), parsed instead of reading it again."""
    p = Path(path)
    if data is None:
        data = read_bytes(p)
    return parse_xml(data, str(p)), str(p)


def _numbers(element: ET.Element, attr: str, count: int, default: tuple[float, ...] | None, where: str) -> np.ndarray:
    text = element.get(attr)
    if text is None:
        if default is None:
            raise ModelFileError(f"{where}: <{element.tag}> needs the attribute {attr}")
        return np.array(default, dtype=np.float64)
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        values = np.zeros(0)
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise ModelFileError(f"{where}: <{element.tag} {attr}={text!r}> must be {count} finite numbers")
    return values


def _number(element: ET.Element, attr: str, default: float | None, where: str) -> float | None:
    if element.get(attr) is None:
        return default
    return float(_numbers(element, attr, 1, None, where)[0])


def rotation_rpy(rpy: np.ndarray) -> np.ndarray:
    """URDF's ``rpy``: ``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z)."""
    r, p, y = rpy
    return axis_angle((0, 0, 1), y) @ axis_angle((0, 1, 0), p) @ axis_angle((1, 0, 0), r)


def axis_angle(axis: tuple[float, ...] | np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` about ``axis`` (normalized here): :func:`dynamics.hinge_rotation`."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    return np.array(dynamics.hinge_rotation(tuple(float(v) for v in a), float(angle)), dtype=np.float64)


def _unit(axis: np.ndarray, where: str) -> np.ndarray:
    norm = float(np.linalg.norm(axis))
    if not norm > 0.0:
        raise ModelFileError(f"{where}: the joint axis {axis.tolist()} has no direction")
    return axis / norm


def _inertia(ixx: float, iyy: float, izz: float, ixy: float, ixz: float, iyz: float) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=np.float64)


def _check_tree(name: str, links: dict[str, FileLink], joints: list[FileJoint], source: str) -> str:
    """The root link; ``ModelFileError`` for a loop, a second root or an unknown link."""
    parent_of: dict[str, str] = {}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ModelFileError(
                    f"{source}: joint {j.name!r} names the link {end!r}, which the file does not define"
                )
        if j.child in parent_of:
            raise ModelFileError(
                f"{source}: link {j.child!r} is the child of joints {parent_of[j.child]!r} and {j.name!r}: "
                "closed kinematic loops are not supported"
            )
        parent_of[j.child] = j.name
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise ModelFileError(
            f"{source}: the links must form one tree with a single root, found roots {roots} "
            "(a closed loop, or disconnected links)"
        )
    seen, stack = set(), [roots[0]]
    while stack:
        link = stack.pop()
        seen.add(link)
        stack.extend(j.child for j in joints if j.parent == link)
    if seen != set(links):
        raise ModelFileError(f"{source}: links {sorted(set(links) - seen)} form a closed loop")
    return roots[0]


URDF_KINDS = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slide", "fixed": "fixed"}


def parse_urdf(path: str | Path, data: bytes | None = None) -> FileModel:
    """A URDF file as a :class:`FileModel` (``data``: its content, see :func:`read`)."""
    root, source = read(path, data)
    if root.tag != "robot":
        raise ModelFileError(f"{source}: a URDF's root element must be <robot>, got <{root.tag}>")
    links: dict[str, FileLink] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise ModelFileError(f"{source}: a <link> has no name")
        where = f"{source}: link {name!r}"
        if name in links:
            raise ModelFileError(f"{where} is defined twice")
        inertial = el.find("inertial")
        if inertial is None:
            links[name] = FileLink(name, 0.0, np.zeros(3), np.zeros((3, 3)))
            continue
        origin = inertial.find("origin")
        xyz = np.zeros(3) if origin is None else _numbers(origin, "xyz", 3, (0, 0, 0), where)
        rot = np.eye(3) if origin is None else rotation_rpy(_numbers(origin, "rpy", 3, (0, 0, 0), where))
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        if mass_el is None or inertia_el is None:
            raise ModelFileError(f"{where}: <inertial> needs <mass> and <inertia>")
        mass = _number(mass_el, "value", None, where)
        assert mass is not None
        if not mass >= 0.0:
            raise ModelFileError(f"{where}: <mass value> must be in [0, inf), got {mass!r}")
        values = [_number(inertia_el, a, 0.0, where) for a in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        local = _inertia(*(float(v) for v in values))  # type: ignore[arg-type]
        links[name] = FileLink(name, mass, xyz, rot @ local @ rot.T)
    joints: list[FileJoint] = []
    for el in root.findall("joint"):
        name = el.get("name")
        if not name:
            raise ModelFileError(f"{source}: a <joint> has no name")
        where = f"{source}: joint {name!r}"
        kind = el.get("type")
        if kind in ("floating", "planar"):
            raise ModelFileError(f"{where}: type {kind!r} (a free base or a planar joint) is not supported")
        if kind not in URDF_KINDS:
            raise ModelFileError(f"{where}: unknown joint type {kind!r}; supported: {sorted(URDF_KINDS)}")
        if el.find("mimic") is not None:
            raise ModelFileError(f"{where}: <mimic> joints are not supported")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise ModelFileError(f"{where}: needs <parent link=...> and <child link=...>")
        origin = el.find("origin")
        xyz = np.zeros(3) if origin is None else _numbers(origin, "xyz", 3, (0, 0, 0), where)
        rot = np.eye(3) if origin is None else rotation_rpy(_numbers(origin, "rpy", 3, (0, 0, 0), where))
        axis_el = el.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if axis_el is None else _numbers(axis_el, "xyz", 3, (1, 0, 0), where)
        lower = upper = effort = None
        limit = el.find("limit")
        if limit is not None:
            effort = _number(limit, "effort", None, where)
            if kind != "continuous":
                lower, upper = _number(limit, "lower", 0.0, where), _number(limit, "upper", 0.0, where)
        elif kind in ("revolute", "prismatic"):
            raise ModelFileError(f"{where}: a {kind} joint needs <limit> (URDF requires it)")
        limited = lower is not None and upper is not None and lower < upper  # lower = upper: URDF's "unset"
        damping = 0.0
        dynamics = el.find("dynamics")
        if dynamics is not None:
            damping = float(_number(dynamics, "damping", 0.0, where))  # type: ignore[arg-type]
            friction = float(_number(dynamics, "friction", 0.0, where))  # type: ignore[arg-type]
            if friction != 0.0:
                raise ModelFileError(f"{where}: <dynamics friction={friction:g}>: joint friction is not supported")
            if damping < 0.0:
                raise ModelFileError(f"{where}: <dynamics damping> must be in [0, inf), got {damping:g}")
        if effort is not None and not effort >= 0.0:
            raise ModelFileError(f"{where}: <limit effort> must be in [0, inf), got {effort:g}")
        joints.append(
            FileJoint(
                name,
                URDF_KINDS[kind],
                parent.get("link", ""),
                child.get("link", ""),
                xyz,
                rot,
                _unit(axis, where) if URDF_KINDS[kind] != "fixed" else np.array([1.0, 0.0, 0.0]),
                lower if limited else None,
                upper if limited else None,
                effort,
                damping,
            )
        )
    if not links:
        raise ModelFileError(f"{source}: the file defines no <link>")
    root_link = _check_tree(root.get("name", ""), links, joints, source)
    return FileModel(root.get("name", ""), links, tuple(joints), root_link, source=source)


def _quat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _mjcf_rotation(el: ET.Element, degrees: bool, eulerseq: str, where: str) -> np.ndarray:
    given = [a for a in ("quat", "euler", "axisangle", "xyaxes", "zaxis") if el.get(a) is not None]
    if len(given) > 1:
        raise ModelFileError(f"{where}: <{el.tag}> gives its orientation twice ({given})")
    if not given:
        return np.eye(3)
    scale = math.pi / 180.0 if degrees else 1.0
    if given[0] == "quat":
        return _quat(_numbers(el, "quat", 4, None, where))
    if given[0] == "axisangle":
        v = _numbers(el, "axisangle", 4, None, where)
        return axis_angle(_unit(v[:3], where), v[3] * scale)
    if given[0] == "euler":
        angles = _numbers(el, "euler", 3, None, where) * scale
        rot = np.eye(3)
        for letter, angle in zip(eulerseq, angles):
            step = axis_angle({"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[letter.lower()], angle)
            rot = rot @ step if letter.islower() else step @ rot  # lower case: about the moving axes
        return rot
    raise ModelFileError(f"{where}: <{el.tag} {given[0]}=...> is not supported; use quat, euler or axisangle")


def parse_mjcf(path: str | Path, data: bytes | None = None) -> FileModel:
    """An MJCF (MuJoCo XML) file as a :class:`FileModel`: the bodies under ``<worldbody>``
    (``data``: its content, see :func:`read`)."""
    root, source = read(path, data)
    if root.tag != "mujoco":
        raise ModelFileError(f"{source}: an MJCF's root element must be <mujoco>, got <{root.tag}>")
    for tag in ("default", "include", "equality", "tendon", "replicate", "frame"):
        if root.find(f".//{tag}") is not None:
            what = "a closed loop" if tag == "equality" else "not supported"
            raise ModelFileError(f"{source}: <{tag}> elements are {what} in a robot file")
    compiler = root.find("compiler")
    degrees, eulerseq = True, "xyz"
    if compiler is not None:
        degrees = compiler.get("angle", "degree") == "degree"
        eulerseq = compiler.get("eulerseq", "xyz")
        if len(eulerseq) != 3 or any(c not in "xyzXYZ" for c in eulerseq):
            raise ModelFileError(f"{source}: <compiler eulerseq={eulerseq!r}> must be three of x, y, z, X, Y, Z")
        if compiler.get("inertiafromgeom") == "true":
            raise ModelFileError(f"{source}: <compiler inertiafromgeom='true'>: give every body its <inertial>")
    g = 9.81
    option = root.find("option")
    if option is not None and option.get("gravity") is not None:
        grav = _numbers(option, "gravity", 3, None, source)
        if grav[0] != 0.0 or grav[1] != 0.0 or grav[2] > 0.0:
            raise ModelFileError(f"{source}: <option gravity> must point along -z, got {grav.tolist()}")
        g = float(-grav[2])
    world = root.find("worldbody")
    if world is None:
        raise ModelFileError(f"{source}: an MJCF needs <worldbody>")
    links: dict[str, FileLink] = {"world": FileLink("world", 0.0, np.zeros(3), np.zeros((3, 3)))}
    joints: list[FileJoint] = []
    # (element, parent link name, the parent's shift: its frame origin relative to its MJCF body frame)
    stack: list[tuple[ET.Element, str, np.ndarray]] = [
        (b, "world", np.zeros(3)) for b in reversed(world.findall("body"))
    ]
    while stack:
        el, parent, parent_shift = stack.pop()
        name = el.get("name")
        if not name:
            raise ModelFileError(f"{source}: every <body> needs a name")
        where = f"{source}: body {name!r}"
        if name in links:
            raise ModelFileError(f"{where} is defined twice")
        if el.get("childclass") is not None:
            raise ModelFileError(f"{where}: childclass is not supported")
        if el.find("freejoint") is not None or any(j.get("type") == "free" for j in el.findall("joint")):
            raise ModelFileError(f"{where}: a free joint (floating base) is not supported")
        pos = _numbers(el, "pos", 3, (0, 0, 0), where) - parent_shift
        rot = _mjcf_rotation(el, degrees, eulerseq, where)
        joint_els = el.findall("joint")
        if len(joint_els) > 1:
            raise ModelFileError(f"{where} has {len(joint_els)} joints: one joint per body is supported")
        shift = np.zeros(3)
        if joint_els:
            j = joint_els[0]
            jname = j.get("name")
            if not jname:
                raise ModelFileError(f"{where}: its <joint> needs a name")
            jwhere = f"{source}: joint {jname!r}"
            kind = j.get("type", "hinge")
            if kind not in ("hinge", "slide"):
                raise ModelFileError(f"{jwhere}: type {kind!r} is not supported; supported: hinge, slide")
            for attr in ("stiffness", "frictionloss", "armature"):
                if float(_number(j, attr, 0.0, jwhere) or 0.0) != 0.0:
                    raise ModelFileError(f"{jwhere}: {attr} is not supported")
            if j.get("class") is not None:
                raise ModelFileError(f"{jwhere}: default classes are not supported")
            shift = _numbers(j, "pos", 3, (0, 0, 0), jwhere)
            lower = upper = None
            limited = j.get("limited", "auto")
            if j.get("range") is not None and limited in ("true", "auto"):
                lo, hi = _numbers(j, "range", 2, None, jwhere)
                scale = math.pi / 180.0 if degrees and kind == "hinge" else 1.0
                lower, upper = float(lo * scale), float(hi * scale)
            effort = None
            if j.get("actuatorfrcrange") is not None:
                effort = float(np.max(np.abs(_numbers(j, "actuatorfrcrange", 2, None, jwhere))))
            joints.append(
                FileJoint(
                    jname,
                    kind,
                    parent,
                    name,
                    pos + rot @ shift,
                    rot,
                    _unit(_numbers(j, "axis", 3, (0, 0, 1), jwhere), jwhere),
                    lower,
                    upper,
                    effort,
                    float(_number(j, "damping", 0.0, jwhere) or 0.0),
                )
            )
        else:
            joints.append(FileJoint(f"{name}_fixed", "fixed", parent, name, pos, rot, np.array([1.0, 0.0, 0.0])))
        inertial = el.find("inertial")
        if inertial is None:
            raise ModelFileError(f"{where}: missing <inertial> (inertias from geoms are not read)")
        mass = float(_number(inertial, "mass", None, where) or 0.0)
        if not mass >= 0.0:
            raise ModelFileError(f"{where}: <inertial mass> must be in [0, inf), got {mass!r}")
        if inertial.get("fullinertia") is not None:
            f = _numbers(inertial, "fullinertia", 6, None, where)
            local = _inertia(*(float(v) for v in f))
        else:
            d = _numbers(inertial, "diaginertia", 3, None, where)
            local = np.diag(d)
        irot = _mjcf_rotation(inertial, degrees, eulerseq, where)
        com = _numbers(inertial, "pos", 3, None, where) - shift
        links[name] = FileLink(name, mass, com, irot @ local @ irot.T)
        stack.extend((b, name, shift) for b in reversed(el.findall("body")))
    efforts: dict[str, float] = {}
    for motor in root.findall("actuator/*"):
        target = motor.get("joint")
        where = f"{source}: actuator {motor.get('name', target)!r}"
        if motor.tag != "motor" or target is None:
            raise ModelFileError(f"{where}: only <motor joint=...> actuators are supported, got <{motor.tag}>")
        if float(_number(motor, "gear", 1.0, where) or 0.0) != 1.0 or motor.get("gear", "1").split()[1:]:
            raise ModelFileError(f"{where}: only gear 1 is supported")
        rng = _numbers(motor, "ctrlrange", 2, None, where)
        efforts[target] = float(np.max(np.abs(rng)))
    known = {j.name for j in joints}
    for target in efforts:
        if target not in known:
            raise ModelFileError(f"{source}: actuator on the unknown joint {target!r}")
    joints = [j if j.name not in efforts else dataclasses.replace(j, effort=efforts[j.name]) for j in joints]
    _check_tree(root.get("model", ""), links, joints, source)
    return FileModel(root.get("model", ""), links, tuple(joints), "world", gravity=g, source=source)
