"""What the connector tasks share: MJCF builders for precision fixtures (recessed holes with
rounded entries) and where a grasp leaves a connector in the hand."""

from __future__ import annotations

import numpy as np

from rlt.envs import scene


def recessed_hole_geoms(prefix: str, hx: float, hy: float, depth: float, wall: float, fillet: float,
                        top: float, rgba: str = "0.85 0.85 0.8 1", floor: bool = True) -> str:
    """Geoms (in the parent body's frame) of a rectangular hole open at z=`top`.

    The hole spans |x| < hx, |y| < hy, from z = top - depth to top. Each wall's inner top edge
    is rounded by a capsule of radius `fillet` (the chamfer that captures small lateral errors;
    without one a sub-millimetre misalignment never seats, DESIGN.md).
    """
    r = fillet
    g = []
    zc = top - depth / 2
    # +-x walls span the full outer width; +-y walls fit between them.
    for sx in (1, -1):
        x_outer = sx * (hx + r + (wall - r) / 2)
        g.append(f'<geom name="{prefix}_wx{sx:+d}" type="box" class="fixture" rgba="{rgba}" '
                 f'pos="{x_outer} 0 {zc}" size="{(wall - r) / 2} {hy + wall} {depth / 2}"/>')
        strip_h = depth - r
        g.append(f'<geom name="{prefix}_sx{sx:+d}" type="box" class="fixture" rgba="{rgba}" '
                 f'pos="{sx * (hx + r / 2)} 0 {top - depth + strip_h / 2}" size="{r / 2} {hy + wall} {strip_h / 2}"/>')
        g.append(f'<geom name="{prefix}_fx{sx:+d}" type="capsule" class="fixture" rgba="{rgba}" '
                 f'fromto="{sx * (hx + r)} {-hy - r} {top - r} {sx * (hx + r)} {hy + r} {top - r}" size="{r}"/>')
    for sy in (1, -1):
        y_outer = sy * (hy + r + (wall - r) / 2)
        g.append(f'<geom name="{prefix}_wy{sy:+d}" type="box" class="fixture" rgba="{rgba}" '
                 f'pos="0 {y_outer} {zc}" size="{hx} {(wall - r) / 2} {depth / 2}"/>')
        strip_h = depth - r
        g.append(f'<geom name="{prefix}_sy{sy:+d}" type="box" class="fixture" rgba="{rgba}" '
                 f'pos="0 {sy * (hy + r / 2)} {top - depth + strip_h / 2}" size="{hx} {r / 2} {strip_h / 2}"/>')
        g.append(f'<geom name="{prefix}_fy{sy:+d}" type="capsule" class="fixture" rgba="{rgba}" '
                 f'fromto="{-hx - r} {sy * (hy + r)} {top - r} {hx + r} {sy * (hy + r)} {top - r}" size="{r}"/>')
    if floor:
        g.append(f'<geom name="{prefix}_floor" type="box" class="fixture" rgba="0.2 0.2 0.2 1" '
                 f'pos="0 0 {top - depth - 0.002}" size="{hx + wall} {hy + wall} 0.002"/>')
    return "\n".join(g)


def in_hand_offset(rng: np.random.Generator, part_hy: float,
                   depth: tuple[float, float] = (-0.004, 0.002)) -> np.ndarray:
    """Where a grasp leaves a connector in the hand (m, hand frame), for the critical-phase reset:
    centred along the closing axis (x; the jaws square it), `depth` lower / higher between the
    fingers (default 4 mm lower to 2 mm higher), and across them anywhere the pads still bear on its
    whole side or it on their whole face (up to |FINGER_PAD_HY - part_hy|; `part_hy`, the part's
    half-width across the fingers). The operator's grasps stay within 1.4 mm across, a VLA's reach
    8 mm (the capture radius; docs/findings.md, 2026-12-22): the critical phase must read where the
    part sits in the hand."""
    across = abs(scene.FINGER_PAD_HY - part_hy)
    return np.array([0.0, rng.uniform(-across, across), rng.uniform(*depth)])
