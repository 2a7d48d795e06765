"""Equations of motion derived from a robot's body tree, written once for every robot.

A robot declares its bodies (:class:`~pendular_envs.robot.Body`: joint, offset, centre of
mass, mass and inertia as functions of the design); this module turns them into the
manipulator form and the state derivative::

    M(q) q'' + b(q, q') = B u - D q',      b = C(q, q') q' - tau_g(q)
    x' = (q', M(q)^-1 (B u - D q' - b(q, q')))

with the recursive Newton-Euler algorithm (RNEA; Featherstone, *Rigid Body Dynamics
Algorithms*, 2008, ch. 5, here with 3-vectors in each body's own frame):

* outward, per body ``i`` with parent ``p``, joint axis ``a`` and joint origin ``r`` in the
  parent's frame, ``E`` the body's orientation in its parent's (the hinge's rotation, the
  identity for a slide)::

      w_i = E^T w_p + q'_i a                                   (hinge)
      dw_i = E^T dw_p + (E^T w_p) x (q'_i a) + q''_i a           (hinge)
      a_i = E^T (a_p + dw_p x r + w_p x (w_p x r))  [+ 2 w_p x (q'_i a) + q''_i a  (slide)]

  (``a_i``: the acceleration of the body's origin; the world's is ``(0, 0, g)``, gravity as
  an upward acceleration of the base);
* the inertial force and its moment about the body's origin, with ``h = m c`` (``c`` the
  centre of mass) and ``I_o = I_c + m (|c|^2 1 - c c^T)`` the inertia about the origin::

      f_i = m a_i + dw_i x h + w_i x (w_i x h),   n_i = I_o dw_i + w_i x (I_o w_i) + h x a_i

  (``w x (I_o w)`` in Euler's form where ``I_o`` is diagonal, :func:`gyroscopic`; the diagonal of
  ``I_o`` as ``m`` times the sum of the other two components' squares, so that a rod's inertia
  about its own axis stays a structural zero);
* inward: ``F_i = f_i + sum_children E_k F_k``, ``N_i = n_i + sum_children (E_k N_k +
  r_k x E_k F_k)``, and the joint's generalized force ``tau_i = a . N_i`` (hinge) or
  ``a . F_i`` (slide).  For a hinge whose axis is not structurally along its parent's rotation
  (:func:`_tumbling`: the Furuta's pendulum), ``E_k F_k`` is formed in the parent's axes,
  ``m a_o + (E dw) x (E h) + (E w) x ((E w) x (E h)) + E F_children`` with ``E w = w_p + q' a``
  and ``E dw = dw_p + w_p x q' a + q'' a``: one rotation of ``h`` instead of the rotation of the
  products, whose sines and cosines the parent's axis would multiply out; and the two moments of
  the parent's rotation alone are formed as their closed-form sum (:func:`_tumbling_share`), so
  the centripetal terms that cancel only through ``sin^2 + cos^2 = 1`` are never formed (the
  Furuta's traced RK4 step 933 -> 867 -> 759 statements, the hand-written equations' 665; planar
  chains never take this form, so their bits stay).

``b(q, q')`` is one such pass with ``q'' = 0`` and gravity, and ``M(q)`` comes from the
composite-rigid-body algorithm (Featherstone, ch. 6: each subtree lumped into one body,
whose force and moment under a unit joint acceleration project on the ancestors' axes);
the solve is :func:`pendular_envs.physics.solve_spd`.  Measured on the acrobot's RK4 step,
unit-acceleration passes of RNEA for ``M`` traced to 613 kernel lines against the composite
bodies' 559 (they rotate each subtree's motion out and its forces back, ``sin^2 + cos^2``
uncancelled).

Everything is generic over the scalar type like :mod:`pendular_envs.physics` (floats, NumPy
arrays, torch tensors, and the traced values of :mod:`pendular_envs.kernels`), and the
arithmetic skips structural zeros and ones: a term whose factor is a literal ``0.0`` (a
zero component of an axis, an offset, a centre of mass or an inertia, or a velocity that a
pass sets to zero) is never formed, so a planar robot's kernels carry only its planar
terms and each column pass of ``M`` only its subtree's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from . import physics

Vec3 = tuple[Any, Any, Any]
Mat3 = tuple[Vec3, Vec3, Vec3]

ZERO: Vec3 = (0.0, 0.0, 0.0)


# structural zeros and ones (:func:`~pendular_envs.physics.structural_zero`), tested inline: the
# helpers run on every operation of the generic (untraced) path


def _add(a: Any, b: Any) -> Any:
    if type(a) is float and a == 0.0:
        return b
    if type(b) is float and b == 0.0:
        return a
    return a + b


def _sub(a: Any, b: Any) -> Any:
    if type(b) is float and b == 0.0:
        return a
    if type(a) is float and a == 0.0:
        return -b
    return a - b


def _mul(a: Any, b: Any) -> Any:
    if type(a) is float:
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
        if a == -1.0:
            return -b
    if type(b) is float:
        if b == 0.0:
            return 0.0
        if b == 1.0:
            return a
        if b == -1.0:
            return -a
    return a * b


def _sum(terms: Sequence[Any]) -> Any:
    total: Any = 0.0
    for t in terms:
        total = _add(total, t)
    return total


def vadd(a: Vec3, b: Vec3) -> Vec3:
    return (_add(a[0], b[0]), _add(a[1], b[1]), _add(a[2], b[2]))


def vscale(s: Any, a: Sequence[Any]) -> Vec3:
    return (_mul(s, a[0]), _mul(s, a[1]), _mul(s, a[2]))


def vdot(a: Sequence[Any], b: Sequence[Any]) -> Any:
    return _sum([_mul(a[0], b[0]), _mul(a[1], b[1]), _mul(a[2], b[2])])


def vcross(a: Sequence[Any], b: Sequence[Any]) -> Vec3:
    return (
        _sub(_mul(a[1], b[2]), _mul(a[2], b[1])),
        _sub(_mul(a[2], b[0]), _mul(a[0], b[2])),
        _sub(_mul(a[0], b[1]), _mul(a[1], b[0])),
    )


def apply(m: Sequence[Sequence[Any]], v: Sequence[Any]) -> Vec3:
    """``m @ v``."""
    return (vdot(m[0], v), vdot(m[1], v), vdot(m[2], v))


def apply_transpose(m: Sequence[Sequence[Any]], v: Sequence[Any]) -> Vec3:
    """``m.T @ v``."""
    return (
        vdot((m[0][0], m[1][0], m[2][0]), v),
        vdot((m[0][1], m[1][1], m[2][1]), v),
        vdot((m[0][2], m[1][2], m[2][2]), v),
    )


def gyroscopic(inertia: Mat3, w: Vec3) -> Vec3:
    """``w x (I w)``.  For an ``I`` diagonal in the body's axes (its off-diagonal entries literal
    zeros) Euler's form ``(w x I w)_k = (I_{k+2} - I_{k+1}) w_{k+1} w_{k+2}`` (indices mod 3), whose
    difference is a structural zero where the two moments are one value (a rod's two transverse
    axes): the Furuta's pendulum then carries no ``I w`` products that cancel only in exact
    arithmetic.  Any other ``I``: the cross product of ``I w``."""
    if any(type(inertia[r][k]) is not float or inertia[r][k] != 0.0 for r in range(3) for k in range(3) if r != k):
        return vcross(w, apply(inertia, w))
    out = []
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        rate = _mul(w[a], w[b])
        if type(rate) is float and rate == 0.0:
            out.append(0.0)
            continue
        big, small = inertia[b][b], inertia[a][a]
        out.append(0.0 if big is small else _mul(_sub(big, small), rate))
    return (out[0], out[1], out[2])


def hinge_rotation(axis: Sequence[float], angle: Any) -> Mat3:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues: ``c 1 + s [a]x + (1 - c) a a^T``),
    with the exact zeros and ones of a principal axis kept literal (a rotation about ``y`` has
    ``E[1][1] = 1.0`` and four ``0.0`` entries)."""
    sin, cos = physics.trig(angle)
    s, c = sin(angle), cos(angle)
    x, y, z = (float(a) for a in axis)
    skew = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    a = (x, y, z)
    versine: Any = None
    rows = []
    for i in range(3):
        row = []
        for j in range(3):
            outer = a[i] * a[j]
            if i == j and outer == 1.0:
                row.append(1.0)  # c + (1 - c): exactly one
                continue
            entry = c if i == j else 0.0
            entry = _add(entry, _mul(skew[i][j], s))
            if outer != 0.0:
                if versine is None:
                    versine = 1.0 - c
                entry = _add(entry, _mul(outer, versine))
            row.append(entry)
        rows.append(tuple(row))
    return tuple(rows)  # type: ignore[return-value]


class Lumped(NamedTuple):
    """Several rigid parts fixed together, as one body (:func:`lump`)."""

    mass: Any
    com: Vec3
    """The mass-weighted mean of the parts' centres of mass."""
    inertia: Mat3
    """The rotational inertia about :attr:`com`."""


def lump(parts: Sequence[tuple[Any, Vec3, Mat3]]) -> Lumped:
    """Parts ``(mass, com, inertia about its com)``, all in one frame, fixed together: the masses
    summed, the centre of mass their mass-weighted mean ``c``, the inertia about ``c`` each part's
    own plus ``m (|r|^2 1 - r r^T)`` with ``r`` its centre of mass from ``c`` (the parallel-axis
    theorem).  One part is returned as it is.  Generic over the scalar type (floats, arrays,
    tensors, traced values); the one composition rule of the URDF/MJCF importer's merged links
    and of :func:`pendular_envs.robot.with_point_masses`."""
    if len(parts) == 1:
        m, c, i = parts[0]
        return Lumped(m, c, i)
    total: Any = parts[0][0]
    for m, _, _ in parts[1:]:
        total = total + m
    moment: Any = ZERO
    for m, c, _ in parts:
        moment = vadd(moment, vscale(m, c))
    centre: Vec3 = tuple(v if physics.structural_zero(v) else v / total for v in moment)
    out: Any = (ZERO,) * 3
    for m, c, ip in parts:
        r = vadd(c, vscale(-1.0, centre))
        rr = vdot(r, r)
        for a in range(3):
            shift = vscale(-1.0, vscale(r[a], r))
            shift = vadd(shift, (rr if a == 0 else 0.0, rr if a == 1 else 0.0, rr if a == 2 else 0.0))
            row = vadd(vadd(out[a], ip[a]), vscale(m, shift))
            out = (*out[:a], row, *out[a + 1 :])
    return Lumped(total, centre, out)


class Link(NamedTuple):
    """One body at one design and configuration: what the passes read."""

    rotation: Mat3 | None
    """``E``: the body's axes in its parent's frame (``None``: a slide, the identity)."""
    origin: Vec3
    """``r``: the joint's origin (this frame's) in the parent's frame."""
    mass: Any
    first_moment: Vec3
    """``h = m c`` in the body's frame."""
    inertia: Mat3
    """``I_o``: the rotational inertia about the body's origin, in the body's axes."""


def links(robot: Any, q: Sequence[Any], design: Any, constants: Any) -> list[Link]:
    """Every body's :class:`Link` at coordinates ``q``."""
    out = []
    for i, body in enumerate(robot.bodies):
        origin = tuple(body.offset(design))
        if body.joint == "slide":
            rotation = None
            origin = vadd(origin, vscale(q[i], body.axis))
        else:
            rotation = hinge_rotation(body.axis, q[i])
        m = body.mass(design, constants)
        c = tuple(body.com(design, constants))
        ic = body.inertia(design, constants)
        # the parallel-axis shift m (|c|^2 1 - c c^T), its diagonal as the squares of the other two
        # components (|c|^2 - c_r^2 would leave a non-structural zero: a rod's own axis)
        inertia = tuple(
            tuple(
                _add(ic[r][k], _mul(m, _sum([_mul(c[j], c[j]) for j in range(3) if j != r])))
                if r == k
                else (_add(ic[r][k], _mul(m, _sub(0.0, _mul(c[r], c[k])))) if r < k else None)
                for k in range(3)
            )
            for r in range(3)
        )
        full = tuple(tuple(inertia[r][k] if r <= k else inertia[k][r] for k in range(3)) for r in range(3))
        out.append(Link(rotation, origin, m, vscale(m, c), full))  # type: ignore[arg-type]
    return out


def _to_body(rotation: Mat3 | None, v: Vec3) -> Vec3:
    return v if rotation is None else apply_transpose(rotation, v)


def _to_parent(rotation: Mat3 | None, v: Vec3) -> Vec3:
    return v if rotation is None else apply(rotation, v)


def _tumbling(axis: Sequence[float], w_parent: Vec3) -> bool:
    """Whether a hinge about ``axis`` turns against a parent's rotation ``w_parent`` that is not
    structurally along it (``axis x w_parent`` not all structural zeros): its rates in its own
    axes then carry the joint's sine and cosine (the Furuta's pendulum; never a planar chain)."""
    za = [float(a) == 0.0 for a in axis]
    zw = [physics.structural_zero(w) for w in w_parent]
    # (axis x w)_k = a_{k+1} w_{k+2} - a_{k+2} w_{k+1}: zero where each product has a zero factor
    return not all((za[(k + 1) % 3] or zw[(k + 2) % 3]) and (za[(k + 2) % 3] or zw[(k + 1) % 3]) for k in range(3))


def _tumbling_share(
    axis: Sequence[float],
    link: Link,
    h: Vec3,
    qd: Any,
    qdd: Any,
    parent: tuple[Vec3, Vec3, Vec3],
    a_o: Vec3,
    children: Vec3,
    moments: tuple[Vec3, Vec3, Vec3],
) -> tuple[Vec3, Vec3]:
    """The force and the moment (about the parent's origin) that a :func:`_tumbling` hinge hands
    its parent, in the parent's axes, formed so that the parent's centripetal terms pair up.

    With ``E w = w_p + q' a`` and ``E dw = dw_p + w_p x q' a + q'' a`` (``E a = a``) the inertial
    force ``E (dw x h + w x (w x h))`` is ``(E dw) x h_p + (E w) x ((E w) x h_p)``, ``h_p = E h``:
    one rotation of ``h`` instead of the products'.  Of the moment ``E n + r x F``, the two terms
    of the parent's rotation alone, ``h_p x (w_p x (w_p x r))`` (in ``E n``: ``h x a`` with the
    origin's centripetal acceleration) and ``r x (w_p x (w_p x h_p))`` (in ``r x F``), are formed
    as their sum ``(w_p . r)(h_p x w_p) + (w_p . h_p)(r x w_p)`` (expand ``w x (w x v) = w (w . v)
    - v |w|^2``; ``h x r + r x h = 0``), whose terms are structural zeros where ``r`` is across
    ``w_p`` (the Furuta's arm: the ``th1'^2`` terms that cancelled only through ``s^2 + c^2 = 1``).
    ``moments``: ``(I_o dw, w x (I_o w), N_children)`` in the body's axes."""
    rot, r, m = link.rotation, link.origin, link.mass
    w_p, dw_p, a_p = parent
    h_p = _to_parent(rot, h)
    rate = vscale(qd, axis)
    dw_r = vadd(dw_p, vadd(vcross(w_p, rate), vscale(qdd, axis)))
    # (E w) x ((E w) x h_p) without w_p x (w_p x h_p): the rate's share
    cross_rate = vadd(
        vadd(vcross(w_p, vcross(rate, h_p)), vcross(rate, vcross(w_p, h_p))), vcross(rate, vcross(rate, h_p))
    )
    own = vadd(vadd(vcross(dw_r, h_p), cross_rate), _to_parent(rot, children))
    centripetal_h = vcross(w_p, vcross(w_p, h_p))
    f_parent = vadd(vscale(m, a_o), vadd(centripetal_h, own))
    # n without h x E^T (w_p x (w_p x r)): I_o dw + w x (I_o w) + h x E^T (a_p + dw_p x r) + N_children
    i_dw, gyro, children_moment = moments
    a_linear = _to_body(rot, vadd(a_p, vcross(dw_p, r)))
    n_linear = vadd(vadd(i_dw, vadd(gyro, vcross(h, a_linear))), children_moment)
    pair = vadd(vscale(vdot(w_p, r), vcross(h_p, w_p)), vscale(vdot(w_p, h_p), vcross(r, w_p)))
    n_parent = vadd(vadd(_to_parent(rot, n_linear), vcross(r, vadd(vscale(m, a_o), own))), pair)
    return f_parent, n_parent


def rnea(
    robot: Any,
    frames: Sequence[Link],
    qd: Sequence[Any],
    qdd: Sequence[Any],
    g: Any,
) -> list[Any]:
    """The generalized forces ``M(q) q'' + C(q, q') q' - tau_g(q)`` of the recursive Newton-Euler
    pass (see the module docstring) at the :func:`links` ``frames``, for gravity ``g`` along
    world ``-z`` (``0.0``: none)."""
    bodies = robot.bodies
    n = len(bodies)
    omega: list[Vec3] = []
    alpha: list[Vec3] = []
    accel: list[Vec3] = []
    anchor: list[Vec3] = []  # the origin's acceleration in the parent's axes
    omega_parent: list[Vec3] = []  # the parent's angular velocity and acceleration, its axes
    alpha_parent: list[Vec3] = []
    accel_parent: list[Vec3] = []
    for i, body in enumerate(bodies):
        link = frames[i]
        if body.parent is None:
            w_p, dw_p, a_p = ZERO, ZERO, (0.0, 0.0, g)
        else:
            w_p, dw_p, a_p = omega[body.parent], alpha[body.parent], accel[body.parent]
        omega_parent.append(w_p)
        alpha_parent.append(dw_p)
        accel_parent.append(a_p)
        r = link.origin
        a_o = vadd(a_p, vadd(vcross(dw_p, r), vcross(w_p, vcross(w_p, r))))
        rate = vscale(qd[i], body.axis)
        if link.rotation is None:
            w, dw = w_p, dw_p
            a = vadd(a_o, vadd(vscale(2.0, vcross(w_p, rate)), vscale(qdd[i], body.axis)))
        else:
            w_in = _to_body(link.rotation, w_p)
            w = vadd(w_in, rate)
            dw = vadd(_to_body(link.rotation, dw_p), vadd(vcross(w_in, rate), vscale(qdd[i], body.axis)))
            a = _to_body(link.rotation, a_o)
        omega.append(w)
        alpha.append(dw)
        accel.append(a)
        anchor.append(a_o)
    force: list[Vec3] = [ZERO] * n
    moment: list[Vec3] = [ZERO] * n
    tau: list[Any] = [0.0] * n
    for i in range(n - 1, -1, -1):
        body, link = bodies[i], frames[i]
        w, dw, a, h = omega[i], alpha[i], accel[i], link.first_moment
        # the force without m a_i, whose rotation back to the parent is exactly m a_o there
        spin = vadd(vadd(vcross(dw, h), vcross(w, vcross(w, h))), force[i])
        i_dw, gyro = apply(link.inertia, dw), gyroscopic(link.inertia, w)
        n_o = vadd(i_dw, vadd(gyro, vcross(h, a)))
        n_total = vadd(n_o, moment[i])
        if link.rotation is None:
            f_total = vadd(vscale(link.mass, a), spin)
            tau[i] = vdot(body.axis, f_total)
        else:
            tau[i] = vdot(body.axis, n_total)
        if body.parent is not None:
            p = body.parent
            if link.rotation is None:
                f_parent = f_total
            elif _tumbling(body.axis, omega_parent[i]):
                f_parent, n_parent = _tumbling_share(
                    body.axis,
                    link,
                    h,
                    qd[i],
                    qdd[i],
                    (omega_parent[i], alpha_parent[i], accel_parent[i]),
                    anchor[i],
                    force[i],
                    (i_dw, gyro, moment[i]),
                )
                force[p] = vadd(force[p], f_parent)
                moment[p] = vadd(moment[p], n_parent)
                continue
            else:
                f_parent = vadd(vscale(link.mass, anchor[i]), _to_parent(link.rotation, spin))
            force[p] = vadd(force[p], f_parent)
            moment[p] = vadd(moment[p], vadd(_to_parent(link.rotation, n_total), vcross(link.origin, f_parent)))
    return tau


def mass_matrix(robot: Any, q: Sequence[Any], design: Any, constants: Any) -> tuple[tuple[Any, ...], ...]:
    """``M(q)`` as rows (symmetric; column ``j`` from a unit-acceleration pass)."""
    return _mass_matrix(robot, links(robot, q, design, constants))


class Composite(NamedTuple):
    """The bodies of one subtree as one rigid body, in the subtree root's frame."""

    mass: Any
    first_moment: Vec3
    """``H``: about the root's origin."""
    inertia: Mat3
    """``J``: the rotational inertia about the root's origin."""


def _absorb(parent: Composite, link: Link, child: Composite) -> Composite:
    """``parent`` with ``child`` (in ``link``'s frame) added, in the parent's frame: with
    ``H_r = E H`` and the origin ``r``, ``H' = m r + H_r`` and ``J' = E J E^T + m (|r|^2 1 - r r^T)
    + 2 (r . H_r) 1 - r H_r^T - H_r r^T`` (the parallel-axis theorem for a first moment off the
    new origin).  The terms without ``H_r`` are added first: for a hinge they are constant
    (the kernels hoist them), the rest varies with the joint."""
    rot, r, m = link.rotation, link.origin, child.mass
    h = _to_parent(rot, child.first_moment)
    if rot is None:
        j = child.inertia
    else:
        half = tuple(apply(rot, col) for col in zip(*child.inertia))  # columns of E J
        rows = tuple(zip(*half))  # E J as rows
        j = tuple(tuple(vdot(rows[a], rot[b]) for b in range(3)) for a in range(3))  # type: ignore[assignment]
    rr, rh = vdot(r, r), vdot(r, h)
    inertia = tuple(
        tuple(
            _sub(
                _add(
                    _add(parent.inertia[a][b], _add(j[a][b], _mul(m, _sub(rr if a == b else 0.0, _mul(r[a], r[b]))))),
                    _mul(2.0, rh) if a == b else 0.0,
                ),
                _add(_mul(r[a], h[b]), _mul(h[a], r[b])),
            )
            for b in range(3)
        )
        for a in range(3)
    )
    first = vadd(vadd(parent.first_moment, vscale(m, r)), h)
    return Composite(_add(parent.mass, m), first, inertia)  # type: ignore[arg-type]


def _mass_matrix(robot: Any, frames: Sequence[Link]) -> tuple[tuple[Any, ...], ...]:
    """The composite-rigid-body algorithm (Featherstone, ch. 6): each joint's unit acceleration
    moves its subtree as one rigid body, whose force ``F`` and moment ``N`` about the joint
    (hinge: ``F = a x H``, ``N = J a``; slide: ``F = m a``, ``N = H x a``), carried inward,
    project on each ancestor's axis as the column's entries."""
    bodies = robot.bodies
    n = len(frames)
    composite = [Composite(link.mass, link.first_moment, link.inertia) for link in frames]
    for i in range(n - 1, -1, -1):
        p = bodies[i].parent
        if p is not None:
            composite[p] = _absorb(composite[p], frames[i], composite[i])
    m: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for j in range(n):
        body, c = bodies[j], composite[j]
        if frames[j].rotation is None:
            f, moment = vscale(c.mass, body.axis), vcross(c.first_moment, body.axis)
        else:
            f, moment = vcross(body.axis, c.first_moment), apply(c.inertia, body.axis)
        i = j
        while True:
            m[i][j] = m[j][i] = vdot(bodies[i].axis, f if frames[i].rotation is None else moment)
            p = bodies[i].parent
            if p is None:
                break
            link = frames[i]
            f = _to_parent(link.rotation, f)
            moment = vadd(_to_parent(link.rotation, moment), vcross(link.origin, f))
            i = p
    return tuple(tuple(row) for row in m)


def bias(robot: Any, q: Sequence[Any], qd: Sequence[Any], design: Any, constants: Any) -> list[Any]:
    """``b(q, q') = C(q, q') q' - tau_g(q)``: the generalized forces at zero acceleration."""
    return rnea(robot, links(robot, q, design, constants), qd, [0.0] * len(qd), constants.g)


def inverse_dynamics(robot: Any, x: Sequence[Any], qdd: Sequence[Any], design: Any, constants: Any) -> list[Any]:
    """The joint forces ``M q'' + C q' - tau_g`` that produce accelerations ``qdd`` in state ``x``
    (controls and damping excluded)."""
    n = len(robot.bodies)
    return rnea(robot, links(robot, x[:n], design, constants), x[n:], qdd, constants.g)


def xdot(robot: Any, x: physics.Components, u: physics.Components, design: Any, constants: Any) -> physics.Components:
    """``dx/dt = (q', M(q)^-1 (B u - D q' - b(q, q')))`` from ``robot``'s body tree.

    x = (q, q') in the order of :attr:`~pendular_envs.robot.Robot.bodies`; u per control
    (control ``j`` drives coordinate ``robot.controls[j].joint``); ``D`` the robot's viscous
    damping per coordinate.
    """
    n = len(robot.bodies)
    q, qd = tuple(x[:n]), tuple(x[n:])
    frames = links(robot, q, design, constants)
    b = rnea(robot, frames, qd, [0.0] * n, constants.g)
    rows = _mass_matrix(robot, frames)
    return qd + physics.solve_spd(rows, physics.joint_forces(robot, u, qd, b, constants))
