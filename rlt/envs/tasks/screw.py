"""Screw installation: drive an M3-sized screw with a hand-held screwdriver.

The right hand holds a screwdriver 10 cm above its tip; the screw stands in a mounting plate
whose axis is tilted by up to 15 degrees. The left hand is the "opposite arm" whose wide-angle
wrist camera watches the screw head from the side (paper Sec. V-A: the critical cues are seen
mostly from the other arm's wrist camera).

Difficulty (paper Sec. V-A):
- sub-millimetre alignment: the bit (a 0.8 mm-radius rounded tip) must drop into a 2 mm wide,
  1.6 mm deep recess in a 5.5 mm head. The recess rim is rounded (0.3 mm), which captures only
  about +-0.7 mm of lateral error; outside that the tip rests on the rim or slides off the head;
- amplified wrist errors: the tip is 15 cm from the hand origin, so 0.2 deg of wrist rotation
  moves it by 0.5 mm;
- tilt: the screw axis is randomly tilted, and the bit only engages when the driver axis is
  within 4 deg of it (and cams out beyond 7 deg while turning);
- keeping the bit engaged while turning: the bit only engages with >= 5 N of axial push
  (ENGAGE_FORCE) and the screw only follows the driver's rotation while it is pressed.
  Turning without pressing, or tilting or lifting the bit while turning, cams out; three
  cam-outs strip the head, and so does pushing over 35 N while turning (OVERLOAD_FORCE: above
  the ~31 N that the hand's drive pushes with when blocked, below the ~38 N of a full-speed
  plunge's impact, so a steady press while turning is not damage): both end the episode as
  "stripped".
- seeing it: the left wrist camera watches the head from ~10 cm, ~2.4 mm per pixel at 64 x 64,
  against a 0.2 mm radial clearance and a 0.3 mm rounded rim.

Mechanics. The screw is a slide and a hinge on its axis, coupled by an equality `<joint
polycoef>` at the thread pitch (0.5 mm per turn, DESIGN.md). The coupling is written as
hinge = slide / coef, not slide = coef * hinge: MuJoCo softens a joint equality by the summed
inverse inertia of both joints, and in the slide form the light hinge made the thread yield
1.5 mm under a 9 N push; in the hinge form it holds to ~1e-11 m. Contact between a round bit
and a round recess transmits no torque, so the drive is modelled as the bit's socket: while
engaged and pressed, each control step adds the driver's rotation about the screw axis
(measured from its orientation, unwrapped) to the target of a second equality that holds the
hinge (`screw_drive`, its polycoef[0] is the target angle). Success = the screw driven down by
its full travel (`TURNS` turns, the last part of a screw's travel before it seats).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rlt.envs import scene
from rlt.envs.base import ARM_ACTION_DIM, BimanualEnv, Graspable
from rlt.envs.fixtures import recessed_hole_geoms
from rlt.envs.geometry import (axis_angle_to_quat, euler_to_quat, quat_conj, quat_mul, quat_rotate,
                               rotation_error)
from rlt.envs.scene import HAND_SIDES
from rlt.envs.teleop import ArmCommand, Teleoperator

# --- screw and thread -------------------------------------------------------------------------
PITCH = 0.0005  # m per turn (M3)
TURNS = 0.6  # turns from start to seated (the last 216 deg): ~4.5 s of wrist turning for the teleop
DRIVE_DEPTH = PITCH * TURNS
SUCCESS_DEPTH = 0.97 * DRIVE_DEPTH  # the hinge lags its drive target a little near the seat
HEAD_R = 0.00275  # head apothem (octagonal head, 5.5 mm across)
HEAD_H = 0.0024
RECESS_R = 0.001  # recess apothem: 0.2 mm radial clearance around the tip
RECESS_DEPTH = 0.0016  # deep enough that the bit does not climb out under side loads
RIM_R = 0.0003  # rounded recess rim: the chamfer that captures ~0.7 mm lateral error
MAX_TILT = np.deg2rad(15.0)
# --- screwdriver (its frame: origin at the grasp point, tip at -z) -------------------------------
TIP_R = 0.0008
DRIVER_LEN = 0.10  # grasp point to tip
HANDLE_R = 0.010
DRIVER_IN_HAND = np.array([0.0, 0.0, -0.05])  # at the hand's grasp site, axis along the hand z
TIP_IN_DRIVER = np.array([0.0, 0.0, -DRIVER_LEN])
# --- engagement (screw-frame quantities; tip = lowest point of the bit, socket = recess floor) ---
ENGAGE_LATERAL = 0.0004
ENGAGE_HEIGHT = 0.0004
ENGAGE_ANGLE = np.deg2rad(4.0)
ENGAGE_FORCE = 5.0  # N of axial push needed for the bit to grip (and to turn the screw)
# N: pushing harder than this while turning strips the head (damage). Above the blocked push
# (~31 N), as Ethernet's RIM_N: at 25 N a steady press saturated into a strip, so a chunk executed
# open loop that pressed while turning failed before it ended (benchmarks/bc_ceiling.py).
OVERLOAD_FORCE = 35.0
CAMOUT_LATERAL = RECESS_R + 0.0004  # beyond this the tip has left the recess
CAMOUT_HEIGHT = 0.0013  # tip lifted most of the way out of the recess
CAMOUT_ANGLE = np.deg2rad(7.0)
SLIP_LIMIT = 0.15  # rad of driver rotation without enough push before the bit cams out
TURNING_RATE = 0.008  # rad/step (smoothed): faster than this, losing the socket is a cam-out
MAX_CAMOUTS = 3  # then the head is stripped (failure)
# --- layout ---------------------------------------------------------------------------------
SCREW_XY = np.array([0.03, 0.07])
MOUNT_Z = 0.04  # mounting plate top (the screw mount's origin)
HOLDER_XY = np.array([0.16, -0.07])
HOLDER_TOP = 0.085  # the driver hangs through a plate this high, handle resting on it
VIEW_DIST = 0.10  # left wrist camera distance to the screw head


def _twist_about_z(q) -> float:
    """Rotation angle about z of q (swing-twist decomposition, q close to a pure z rotation)."""
    return float(2.0 * np.arctan2(q[3], q[0]))


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _head_geoms() -> str:
    """Octagonal head with a rounded-rim octagonal recess, in the screw body's frame.

    The recess is the intersection of the walls' inner half-spaces, so the overlapping boxes
    never intrude into it. Per side: a lower wall up to the rim, an upper wall set back by the
    rim radius and a capsule on the inner top edge (the rounded rim).
    """
    g = []
    floor_top = HEAD_H - RECESS_DEPTH
    g.append(f'<geom name="head_floor" type="cylinder" class="fixture" size="{HEAD_R} {floor_top / 2}" '
             f'pos="0 0 {floor_top / 2}" rgba="0.75 0.75 0.8 1"/>')
    half_t = HEAD_R * np.tan(np.pi / 8)
    lo_h = RECESS_DEPTH - RIM_R
    for k in range(8):
        phi = k * np.pi / 4
        c, s = np.cos(phi), np.sin(phi)
        rin = RECESS_R
        rm = (HEAD_R + rin) / 2
        g.append(f'<geom name="head_wall{k}" type="box" class="fixture" rgba="0.75 0.75 0.8 1" '
                 f'pos="{rm * c} {rm * s} {floor_top + lo_h / 2}" axisangle="0 0 1 {phi}" '
                 f'size="{(HEAD_R - rin) / 2} {half_t} {lo_h / 2}"/>')
        rin2 = RECESS_R + RIM_R
        rm2 = (HEAD_R + rin2) / 2
        g.append(f'<geom name="head_top{k}" type="box" class="fixture" rgba="0.75 0.75 0.8 1" '
                 f'pos="{rm2 * c} {rm2 * s} {HEAD_H - RIM_R / 2}" axisangle="0 0 1 {phi}" '
                 f'size="{(HEAD_R - rin2) / 2} {half_t} {RIM_R / 2}"/>')
        L = rin2 * np.tan(np.pi / 8)
        z = HEAD_H - RIM_R
        p0 = (rin2 * c + L * s, rin2 * s - L * c)
        p1 = (rin2 * c - L * s, rin2 * s + L * c)
        g.append(f'<geom name="head_rim{k}" type="capsule" class="fixture" rgba="0.6 0.6 0.65 1" size="{RIM_R}" '
                 f'fromto="{p0[0]} {p0[1]} {z} {p1[0]} {p1[1]} {z}"/>')
    # A dark mark on the head top shows its rotation to the cameras (visual only).
    g.append(f'<geom name="head_mark" type="box" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1" '
             f'pos="{(HEAD_R + RECESS_R + RIM_R) / 2} 0 {HEAD_H + 0.0001}" size="{(HEAD_R - RECESS_R - RIM_R) / 2} 0.0004 0.0001"/>')
    return "\n".join(g)


class ScrewEnv(BimanualEnv):
    task_name = "screw"
    instruction = "install the screw with the screwdriver"
    graspables = (Graspable("driver", "right"),)
    force_bodies = ("driver",)

    def task_xml(self) -> scene.TaskXml:
        holder = recessed_hole_geoms("holder", 0.004, 0.004, 0.01, 0.008, 0.001, top=HOLDER_TOP,
                                     rgba="0.4 0.5 0.4 1", floor=False)
        coef = PITCH / (2 * np.pi)
        hinge_lo = -2 * np.pi * TURNS
        worldbody = f"""
    <body name="pedestal" pos="{SCREW_XY[0]} {SCREW_XY[1]} 0">
      <geom name="pedestal" type="box" class="fixture" pos="0 0 {(MOUNT_Z - 0.012) / 2}" size="0.016 0.016 {(MOUNT_Z - 0.012) / 2}" rgba="0.3 0.3 0.35 1"/>
    </body>
    <body name="screw_mount" pos="{SCREW_XY[0]} {SCREW_XY[1]} {MOUNT_Z}">
      <geom name="mount_plate" type="box" class="fixture" pos="0 0 -0.004" size="0.022 0.022 0.004" rgba="0.85 0.55 0.2 1"/>
      <geom name="mount_stripe" type="box" contype="0" conaffinity="0" pos="0 -0.018 0.0001" size="0.02 0.0015 0.0001" rgba="0.2 0.2 0.2 1"/>
      <body name="screw" pos="0 0 {DRIVE_DEPTH}">
        <joint name="screw_slide" type="slide" axis="0 0 1" armature="0.1" damping="1"/>
        <joint name="screw_hinge" type="hinge" axis="0 0 1" armature="0.001" range="{hinge_lo} 0.5" solreflimit="0.004 1"/>
        <inertial pos="0 0 0" mass="0.02" diaginertia="1e-5 1e-5 1e-5"/>
        {_head_geoms()}
        <geom name="screw_shank" type="cylinder" contype="0" conaffinity="0" size="0.0014 0.003" pos="0 0 -0.003" rgba="0.6 0.6 0.6 1"/>
        <site name="screw_socket" pos="0 0 {HEAD_H - RECESS_DEPTH}" size="0.0005" rgba="0 1 0 0.5" group="3"/>
      </body>
    </body>
    <body name="holder" pos="{HOLDER_XY[0]} {HOLDER_XY[1]} 0">
      {holder}
      <geom name="holder_post" type="box" class="fixture" pos="-0.014 0 {(HOLDER_TOP - 0.01) / 2}" size="0.005 0.012 {(HOLDER_TOP - 0.01) / 2}" rgba="0.4 0.5 0.4 1"/>
    </body>
    <body name="driver" pos="{HOLDER_XY[0]} {HOLDER_XY[1]} {HOLDER_TOP + 0.03}">
      <freejoint name="driver_free"/>
      <!-- A real driver's mass and inertia; a few-gram rigid body makes the bit's contacts soft. -->
      <inertial pos="0 0 -0.01" mass="0.12" diaginertia="2e-4 2e-4 2e-5"/>
      <geom name="driver_handle" type="cylinder" class="object" size="{HANDLE_R} 0.035" pos="0 0 0.005" rgba="0.85 0.15 0.1 1"/>
      <geom name="driver_collar" type="cylinder" class="object" size="0.003 0.004" pos="0 0 -0.034" rgba="0.2 0.2 0.2 1"/>
      <geom name="driver_shaft" type="cylinder" class="object" size="0.0015 0.0275" pos="0 0 -0.0625" rgba="0.7 0.7 0.75 1"/>
      <geom name="driver_tip" type="capsule" class="object" fromto="0 0 {-DRIVER_LEN + TIP_R} 0 0 -0.089" size="{TIP_R}" rgba="0.9 0.9 0.3 1"/>
      <site name="driver_grasp" pos="0 0 0" size="0.002" group="3"/>
      <site name="driver_tip" pos="{TIP_IN_DRIVER[0]} {TIP_IN_DRIVER[1]} {TIP_IN_DRIVER[2]}" size="0.0005" group="3"/>
    </body>"""
        equality = f"""
    <weld name="driver_grasp" body1="right_hand" body2="driver" active="false" solref="0.005 1"/>
    <joint name="screw_thread" joint1="screw_hinge" joint2="screw_slide" polycoef="0 {1.0 / coef} 0 0 0" solref="0.004 1" solimp="0.95 0.99 0.0001"/>
    <joint name="screw_drive" joint1="screw_hinge" polycoef="0 0 0 0 0" solref="0.02 1"/>"""
        return scene.TaskXml(worldbody=worldbody, equality=equality)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        m = self.model
        self._tip_geom = m.geom("driver_tip").id
        self._head_geoms = {m.geom(i).id for i in range(m.ngeom) if m.geom(i).name.startswith("head_")}
        self._mount = m.body("screw_mount").id
        self._slide_adr = m.jnt_qposadr[m.joint("screw_slide").id]
        self._hinge_adr = m.jnt_qposadr[m.joint("screw_hinge").id]
        self._hinge_range = m.jnt_range[m.joint("screw_hinge").id].copy()
        self._f6 = np.zeros(6)
        self._drive_eq = m.equality("screw_drive").id

    def grasp_width(self, body: str) -> float:
        return HANDLE_R  # fingers rest on the handle (visual only)

    # --- geometry helpers ----------------------------------------------------------------------
    def screw_axis(self) -> np.ndarray:
        return quat_rotate(self.data.xquat[self._mount], np.array([0.0, 0.0, 1.0]))

    def mount_quat(self) -> np.ndarray:
        return self.data.xquat[self._mount].copy()

    def socket_pos(self) -> np.ndarray:
        return self.site_pos("screw_socket")

    def tip_offset(self) -> np.ndarray:
        """The bit tip's offset from the recess floor centre (world frame, m)."""
        return self.site_pos("driver_tip") - self.socket_pos()

    def tip_in_screw(self) -> tuple[float, float]:
        """(lateral distance, height along the axis) of the bit tip from the recess floor centre."""
        a = self.screw_axis()
        d = self.tip_offset()
        h = float(d @ a)
        return float(np.linalg.norm(d - h * a)), h

    def driver_axis(self) -> np.ndarray:
        return quat_rotate(self.body_quat("driver"), np.array([0.0, 0.0, 1.0]))

    def axis_error(self) -> float:
        """Angle (rad) between the driver axis and the screw axis."""
        return float(np.arccos(np.clip(self.driver_axis() @ self.screw_axis(), -1.0, 1.0)))

    def driver_twist(self) -> float:
        """Driver rotation about the screw axis, in (-pi, pi] (unwrapped by the caller)."""
        return _twist_about_z(quat_mul(quat_conj(self.mount_quat()), self.body_quat("driver")))

    def screw_depth(self) -> float:
        return float(-self.data.qpos[self._slide_adr])

    def tip_force(self) -> float:
        """Axial push (N) of the bit on the screw head, from the last physics substep."""
        a = self.screw_axis()
        total = 0.0
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            g1, g2 = c.geom1, c.geom2
            if (g1 == self._tip_geom and g2 in self._head_geoms) or (g2 == self._tip_geom and g1 in self._head_geoms):
                mujoco.mj_contactForce(self.model, self.data, i, self._f6)
                total += self._f6[0] * abs(float(c.frame[:3] @ a))
        return total

    def view_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Left hand pose whose wrist camera looks at the screw head from the front-left side."""
        head = self.socket_pos()
        elev, azim = np.deg2rad(35.0), np.deg2rad(200.0)
        cam = head + VIEW_DIST * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
        f = (head - cam) / np.linalg.norm(head - cam)
        x = np.cross(f, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        z = -f
        y = np.cross(z, x)
        r_cam_world = np.column_stack([x, y, z])
        # The wrist camera's axes in the hand frame (scene._hand_xml: xyaxes="1 0 0 0 0.84 0.54").
        yc = np.array([0.0, 0.84, 0.54]) / np.linalg.norm([0.0, 0.84, 0.54])
        r_cam_hand = np.column_stack([[1.0, 0.0, 0.0], yc, np.cross([1.0, 0.0, 0.0], yc)])
        r_hand = r_cam_world @ r_cam_hand.T
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, r_hand.flatten())
        return cam - r_hand @ np.array([0.0, -0.045, -0.02]), q

    # --- reset -------------------------------------------------------------------------------
    def _reset_task(self, setting: str, rng: np.random.Generator) -> None:
        m = self.model
        self.screw_xy = SCREW_XY + rng.uniform(-0.02, 0.02, 2)
        self.tilt = rng.uniform(0.0, MAX_TILT)
        azim = rng.uniform(0, 2 * np.pi)
        q_mount = quat_mul(axis_angle_to_quat(self.tilt * np.array([np.cos(azim), np.sin(azim), 0.0])),
                           euler_to_quat(0, 0, rng.uniform(-np.pi, np.pi)))
        m.body_pos[m.body("pedestal").id, :2] = self.screw_xy
        m.body_pos[self._mount, :2] = self.screw_xy
        m.body_quat[self._mount] = q_mount
        self.holder_xy = HOLDER_XY + rng.uniform(-0.015, 0.015, 2)
        m.body_pos[m.body("holder").id, :2] = self.holder_xy
        # Socket state: not engaged, drive target at the start position.
        self.engaged = False
        self.cam_outs = 0
        self.drive_target = 0.0
        self.slip = 0.0
        self.twist_rate = 0.0
        self.press = 0.0
        self.overloaded = False
        self._prev_twist = None
        m.eq_data[self._drive_eq, 0] = 0.0
        mujoco.mj_kinematics(m, self.data)
        view_pos, view_q = self.view_pose()
        if setting == "critical":
            self.set_hand_pose("left", view_pos + rng.uniform(-0.01, 0.01, 3), view_q)
            # Where the critical phase starts: the bit 1-3 cm above the recess, up to 8 mm and 5 deg off.
            a = self.screw_axis()
            err_axis = np.cross(a, rng.standard_normal(3))
            err_axis /= np.linalg.norm(err_axis)
            q_driver = quat_mul(axis_angle_to_quat(err_axis * rng.uniform(0.0, np.deg2rad(5.0))),
                                quat_mul(q_mount, euler_to_quat(0, 0, rng.uniform(-np.pi, np.pi))))
            lateral = np.cross(a, rng.standard_normal(3))
            lateral *= rng.uniform(0.0, 0.008) / np.linalg.norm(lateral)
            tip = self.socket_pos() + a * rng.uniform(0.01, 0.03) + lateral
            # The driver sits slightly off-centre and tilted in the hand (as after a real grasp).
            rel_pos = DRIVER_IN_HAND + np.array([*rng.uniform(-0.001, 0.001, 2), 0.0])
            rel_q = euler_to_quat(*rng.uniform(-0.02, 0.02, 2), 0.0)
            q_hand = quat_mul(q_driver, quat_conj(rel_q))
            p_driver = tip - quat_rotate(q_driver, TIP_IN_DRIVER)
            self.set_hand_pose("right", p_driver - quat_rotate(q_hand, rel_pos), q_hand)
            self.place_in_hand("driver", rel_pos, rel_q)
            self.was_grasped = True
        else:
            self.set_hand_pose("left", scene.HOME_POS["left"])
            self.set_hand_pose("right", scene.HOME_POS["right"])
            self.set_free_body_pose("driver", [*self.holder_xy, HOLDER_TOP + 0.030],
                                    euler_to_quat(0, 0, rng.uniform(-np.pi, np.pi)))
            self.was_grasped = False

    # --- the socket: engagement, turning, cam-out --------------------------------------------------
    def _apply_action(self, a: np.ndarray) -> None:
        self._update_socket()
        super()._apply_action(a)

    def _update_socket(self) -> None:
        """Advance the bit/recess state from the state at the end of the last control step."""
        twist = self.driver_twist()
        dtw = 0.0 if self._prev_twist is None else _wrap(twist - self._prev_twist)
        self._prev_twist = twist
        self.twist_rate = 0.7 * self.twist_rate + 0.3 * dtw
        self.press = 0.5 * self.press + 0.5 * self.tip_force()
        lateral, height = self.tip_in_screw()
        angle = self.axis_error()
        grasped = self.is_grasped("driver")
        pressed = self.press >= ENGAGE_FORCE
        if not self.engaged:
            # A spinning bit skips over the recess: it must be (nearly) still to seat.
            if (grasped and pressed and lateral < ENGAGE_LATERAL and height < ENGAGE_HEIGHT
                    and angle < ENGAGE_ANGLE and abs(self.twist_rate) < TURNING_RATE):
                self.engaged = True
                self.slip = 0.0
        else:
            if self.press > OVERLOAD_FORCE and abs(dtw) > 0.0:
                self.overloaded = True  # crushed the recess while turning: stripped (damage_check)
            if pressed:
                # The bit grips: the screw follows the driver's rotation about its axis.
                self.drive_target = float(np.clip(self.drive_target + dtw, *self._hinge_range))
                self.slip = 0.0
            else:
                self.slip += abs(dtw)  # turning without push: the bit rides up the recess
            lost = (not grasped or lateral > CAMOUT_LATERAL or height > CAMOUT_HEIGHT
                    or angle > CAMOUT_ANGLE)
            if self.slip > SLIP_LIMIT or (lost and abs(self.twist_rate) > TURNING_RATE):
                self.engaged = False
                self.cam_outs += 1
            elif lost:
                self.engaged = False  # lifted off calmly: no damage
        self.model.eq_data[self._drive_eq, 0] = self.drive_target

    # --- detectors ---------------------------------------------------------------------------
    def is_success(self) -> bool:
        return bool(self.screw_depth() >= SUCCESS_DEPTH)

    def in_critical_phase(self) -> bool:
        return bool(self.is_grasped("driver")
                    and np.linalg.norm(self.site_pos("driver_tip") - self.socket_pos()) < 0.04)

    def damage_check(self) -> str | None:
        return "stripped" if self.overloaded else None

    def task_failure(self) -> str | None:
        if self.is_grasped("driver"):
            self.was_grasped = True
        if self.was_grasped and not self.is_grasped("driver") and not self.is_success():
            return "dropped"
        if self.cam_outs >= MAX_CAMOUTS:
            return "stripped"
        if self.site_pos("driver_tip")[2] < -0.01:
            return "fell"
        return None

    def task_state(self) -> dict[str, float]:
        lateral, height = self.tip_in_screw()
        d = self.tip_offset()  # where the bit is, not just how far
        # which way the driver must turn to align (world frame; |.| = sin of axis_error), not just how far
        r = np.cross(self.driver_axis(), self.screw_axis())
        return {"tip_lateral": lateral, "tip_height": height, "tip_dx": float(d[0]), "tip_dy": float(d[1]),
                "align_rx": float(r[0]), "align_ry": float(r[1]), "align_rz": float(r[2]),
                "axis_error_deg": float(np.rad2deg(self.axis_error())),
                "tilt_deg": float(np.rad2deg(self.tilt)), "depth": self.screw_depth(),
                "turns": float(-self.data.qpos[self._hinge_adr] / (2 * np.pi)), "engaged": float(self.engaged),
                "press": float(self.press), "cam_outs": float(self.cam_outs)}


@dataclass
class ScrewCommand(ArmCommand):
    """An arm command whose rotation is limited separately about the screw axis (twist: the fast
    turning motion) and across it (swing). While the bit is pinned in the recess a fast swing
    would lever the tip against the recess wall (the hand rotates about the wrist, 15 cm above
    the tip, faster than its translation can follow), so the drive keeps the swing slow."""

    axis: np.ndarray | None = None
    twist_speed: float = 0.3
    swing_speed: float = 0.3


class ScrewTeleop(Teleoperator):
    """Grasp the driver, carry it above the screw, align tip and axis, press, and turn.

    Every step it recomputes the hand pose that puts the bit where it wants it, from the
    driver's actual pose in the hand (so grasp offsets and slips are handled), and it rotates
    about the bit tip rather than the wrist (a human watching the tip does the same).
    """

    HOVER = RECESS_DEPTH + 0.0025  # m above the recess floor (2.5 mm above the head) where it aligns
    # How far below the recess floor it aims when pressing: the drive's spring on that lag is the
    # push (scene.K_POS: ~11 N), well above ENGAGE_FORCE and below OVERLOAD_FORCE.
    PRESS = 0.0018
    PRESS_SPEED = 0.16  # translation speed while turning

    def task_reset(self) -> None:
        self.turn_speed = float(self.rng.uniform(0.65, 0.9))  # this episode's wrist-turn effort
        self.descending = False
        self._hold: ScrewCommand | None = None  # what "holding still" means right now

    def act(self, obs=None) -> np.ndarray:
        """Base behaviour, except that a pause while pressing keeps the bit pressed and aligned.

        The base pause stops all motion commands; a person
        pausing mid-screw keeps pushing and only stops turning (otherwise every pause cams out).
        """
        paused_before, n_pauses = self.pause_left > 0, self.stats.pauses
        action = super().act(obs)
        if (paused_before or self.stats.pauses > n_pauses) and self._hold is not None:
            i = HAND_SIDES.index("right") * ARM_ACTION_DIM
            hold = self._servo(self.env, "right", self._hold, self.env.critical_latched)
            action[i : i + 6] = np.clip(action[i : i + 6] + hold[:6], -1.0, 1.0)
        return action

    # --- helpers --------------------------------------------------------------------------
    def _servo(self, env, side, cmd, critical):
        a = super()._servo(env, side, cmd, critical)
        if isinstance(cmd, ScrewCommand) and cmd.quat is not None and cmd.axis is not None:
            _, quat = env.target_pose(side)
            r = self.config.gain * rotation_error(quat, cmd.quat) / env.config.max_drot
            twist = (r @ cmd.axis) * cmd.axis
            swing = r - twist
            for v, lim in ((twist, cmd.twist_speed), (swing, cmd.swing_speed)):
                n = np.linalg.norm(v)
                if n > lim:
                    v *= lim / n
            a[3:6] = twist + swing
        return a

    def _hand_for_driver(self, env: ScrewEnv, tip, q_driver) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose that puts the bit tip at `tip` with the driver at orientation `q_driver`."""
        hp, hq = env.hand_pose("right")
        hq_inv = quat_conj(hq)
        rel_q = quat_mul(hq_inv, env.body_quat("driver"))
        rel_p = quat_rotate(hq_inv, env.body_pos("driver") - hp)
        q_hand = quat_mul(q_driver, quat_conj(rel_q))
        p_driver = np.asarray(tip) - quat_rotate(q_driver, TIP_IN_DRIVER)
        return p_driver - quat_rotate(q_hand, rel_p), q_hand

    def _aligned_driver_quat(self, env: ScrewEnv, dtwist: float = 0.0) -> np.ndarray:
        """Driver orientation along the screw axis, keeping its current twist (plus `dtwist`)."""
        return quat_mul(env.mount_quat(), euler_to_quat(0, 0, env.driver_twist() + dtwist))

    def contact_reached(self, env: ScrewEnv) -> bool:
        lateral, height = env.tip_in_screw()
        return bool(lateral < HEAD_R and height < RECESS_DEPTH + 0.0003)

    # --- the script -------------------------------------------------------------------------
    def arm_commands(self, env: ScrewEnv) -> dict[str, ArmCommand]:
        view_pos, view_q = env.view_pose()
        left = ArmCommand(pos=view_pos, quat=view_q)
        self._hold = None
        if not env.is_grasped("driver"):
            self.descending = False
            hand_target = env.site_pos("driver_grasp") + np.array([0, 0, 0.05])
            return {"left": left, "right": self.grasp_command(env, "right", "driver", hand_target, np.array([1.0, 0, 0, 0]),
                                                              (0, 0, 1), close_within=0.006)}
        tip = env.site_pos("driver_tip")
        if np.linalg.norm(tip[:2] - env.holder_xy) < 0.02 and tip[2] < HOLDER_TOP + 0.01:
            # Still in the holder: lift it straight out before going anywhere.
            pos, q = env.hand_pose("right")
            return {"left": left, "right": ArmCommand(pos=pos + np.array([0, 0, 0.03]), quat=q, grip=1.0)}
        a = env.screw_axis()
        socket = env.socket_pos()
        lateral, height = env.tip_in_screw()
        lat_vec = (tip - socket) - height * a
        angle = env.axis_error()
        if env.engaged:
            # Turn: press along the axis and rotate the wrist about the driver axis (clockwise).
            pos, q = self._hand_for_driver(env, socket - a * self.PRESS,
                                           self._aligned_driver_quat(env, -self.turn_speed * env.config.max_drot))
            cmd = ScrewCommand(pos=pos, quat=q, grip=1.0, speed=self.PRESS_SPEED, axis=a,
                               twist_speed=self.turn_speed, swing_speed=0.2)
            hold_pos, hold_q = self._hand_for_driver(env, socket - a * self.PRESS, self._aligned_driver_quat(env))
            self._hold = ScrewCommand(pos=hold_pos, quat=hold_q, grip=1.0, speed=self.PRESS_SPEED, axis=a)
            return {"left": left, "right": cmd}
        in_recess = lateral < CAMOUT_LATERAL and height < RECESS_DEPTH
        # Hysteresis: start down only when well centred; once pressing, the servo slides the tip
        # over the rounded rim into the recess, so only give up when it is clearly on the head top.
        lat_tol = 0.0011 if self.descending else 0.0005
        ang_tol = np.deg2rad(3.0) if self.descending else np.deg2rad(2.0)
        if in_recess or (lateral < lat_tol and angle < ang_tol and height < self.HOVER + 0.002):
            # Aligned (or already in the recess): press down; the rounded rim guides the bit in.
            self.descending = True
            tip_target = socket - a * self.PRESS
            contact = True
        else:
            self.descending = False
            if lateral > 0.0015 and height < RECESS_DEPTH + 0.003:
                # Off the recess and low (on the head or beside it): straight up first.
                tip_target = socket + lat_vec + a * (RECESS_DEPTH + 0.004)
            else:
                hover = self.HOVER if lateral < 0.003 else 0.012
                tip_target = socket + a * hover
            contact = height < 0.02
        pos, q = self._hand_for_driver(env, tip_target, self._aligned_driver_quat(env))
        self._hold = ScrewCommand(pos=pos, quat=q, grip=1.0, axis=a) if self.descending else None
        return {"left": left, "right": ScrewCommand(pos=pos, quat=q, grip=1.0, contact=contact, axis=a)}
