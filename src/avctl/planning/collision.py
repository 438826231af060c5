"""The planner's collision test: oriented rectangles, compiled (separating axes).

``first_collision`` walks one candidate trajectory and every road user's predicted poses step by
step and returns the first step at which the car's footprint touches one of them. It is tested
against commonroad-drivability-checker's ``RectOBB`` (``tests/planning/test_collision.py``): the
same answer on random rectangles, at a fraction of the cost of building its objects for every
candidate.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def rectangles_overlap(cx, cy, c, s, hl, hw, ox, oy, oc, os_, ohl, ohw):  # type: ignore[no-untyped-def]
    """Whether two oriented rectangles overlap: centres, cos/sin of their headings, half lengths
    and half widths [m] (the separating-axis test on the four edge normals)."""
    dx, dy = ox - cx, oy - cy
    for ax, ay in ((c, s), (-s, c), (oc, os_), (-os_, oc)):  # each rectangle's two edge normals
        d = abs(dx * ax + dy * ay)
        r1 = hl * abs(c * ax + s * ay) + hw * abs(-s * ax + c * ay)
        r2 = ohl * abs(oc * ax + os_ * ay) + ohw * abs(-os_ * ax + oc * ay)
        if d > r1 + r2:
            return False
    return True


@njit(cache=True)
def first_collision(x, y, psi, v, front, rear, half_w, headway_s, ramp_steps, ox, oy, opsi, ov, olen, owid):  # type: ignore[no-untyped-def]
    """The first step ``k >= 1`` at which the car's footprint touches a road user, or -1 (the
    present, step 0, is what it is).

    The car's reference point at ``(x[k], y[k])`` heading ``psi[k]``: its footprint reaches
    ``front + v[k] headway_s min(1, k / ramp_steps)`` ahead (a headway that a candidate has
    ``ramp_steps`` to open), ``rear`` behind and ``half_w`` to either side [m]. Road user ``i`` is
    the rectangle ``olen[i]`` x ``owid[i]`` centred at ``(ox[i, k], oy[i, k])`` heading
    ``opsi[i, k]`` (NaN: not there), grown as far ahead by its speed ``ov[i, k]``: the headway
    works both ways, for a car closing from behind cannot brake for ours.
    """
    n_users = ox.shape[0]
    for k in range(1, x.shape[0]):
        c, s = math.cos(psi[k]), math.sin(psi[k])
        ramp = headway_s * min(1.0, k / max(ramp_steps, 1.0))
        ahead = front + v[k] * ramp
        hl = 0.5 * (ahead + rear)
        shift = 0.5 * (ahead - rear)
        cx, cy = x[k] + shift * c, y[k] + shift * s
        reach = math.sqrt(hl * hl + half_w * half_w)
        for i in range(n_users):
            px, py = ox[i, k], oy[i, k]
            if px != px:  # NaN: not there at this step
                continue
            speed = ov[i, k]
            grow = 0.5 * speed * ramp if speed > 0.0 else 0.0  # (NaN: not known, no growth)
            ohl, ohw = 0.5 * olen[i] + grow, 0.5 * owid[i]
            r = reach + math.sqrt(ohl * ohl + ohw * ohw)
            oc, os_ = math.cos(opsi[i, k]), math.sin(opsi[i, k])
            px, py = px + grow * oc, py + grow * os_
            if (px - cx) ** 2 + (py - cy) ** 2 > r * r:
                continue
            if rectangles_overlap(cx, cy, c, s, hl, half_w, px, py, oc, os_, ohl, ohw):
                return k
    return -1


def footprint_overlaps(
    x: float, y: float, psi: float, length: float, width: float, ox: float, oy: float, opsi: float, olen: float,
    owid: float,
) -> bool:  # fmt: skip
    """Whether two rectangles centred at (x, y) and (ox, oy) overlap (for tests and one-off checks)."""
    return bool(
        rectangles_overlap(
            x,
            y,
            math.cos(psi),
            math.sin(psi),
            0.5 * length,
            0.5 * width,
            ox,
            oy,
            math.cos(opsi),
            math.sin(opsi),
            0.5 * olen,
            0.5 * owid,
        )  # fmt: skip
    )


__all__ = ["first_collision", "footprint_overlaps", "rectangles_overlap"]
