"""Zip-tie fastening: thread a deformable tail through the head's narrow slot, bimanually.

The left hand holds the head (a small block with a square through-slot, on a short strap
tab); the right hand holds the tail's grip end, from which a flexible tail (a chain of thin
capsules on sprung hinge joints) hangs down. The tip must enter the slot from above and the
tail be pushed through it by `THREAD_LEN`, where the pawl (a weld, activated in `step`)
locks it.

Difficulty (paper Sec. V-A): both arms matter: the head must be presented with its slot
upright and still while the tail tip is aligned over it. The clearance is 0.25 mm per side
(0.55 mm at the tapered tip, plus a 0.5 mm entry fillet), and the tip is not rigidly attached to
the hand: it hangs ~8 cm below the fingers on a sprung chain, lags and swings when the hand
moves, and its rest offset depends on how the grip sits in the hand. So the tip has to be
located from the wrist cameras and the hand must settle before the descent. A tip that
lands on the rim or beside the head does not enter: the tail bends away and the operator
has to lift it and realign; pushed with the grip off the slot axis, the tail tilts in the slot
and wedges. A tail bent to its joint limit counts as kinked (failure). At the critical reset (camera
geometry at 20 resets, 64 x 64) the left wrist camera, on the hand that holds the head, sees the
slot from ~3 cm: 0.7-0.8 mm per pixel; the right one from ~13 cm: 3.0-3.5 mm per pixel. The
0.25 mm fit is below a pixel in both.
"""

from __future__ import annotations

import numpy as np

from rlt.envs import scene
from rlt.envs.base import BimanualEnv, Graspable
from rlt.envs.fixtures import recessed_hole_geoms
from rlt.envs.geometry import axis_angle_to_quat, euler_to_quat, quat_conj, quat_mul, quat_rotate
from rlt.envs.teleop import ArmCommand, Teleoperator

# --- tail (the strap): a rigid grip end, then a chain of capsules ------------------------
TAIL_R = 0.001  # capsule radius of the tail links (2 mm "strap")
TIP_R = 0.0007  # the last link tapers: a pointed tip, as on a real zip tie
N_LINKS = 10
LINK_LEN = 0.007  # 7 cm of free tail below the grip
GRIP_HALF = (0.0006, 0.0024, 0.010)  # grip strap half sizes: thickness, width, length
GRIP_SITE_Z = 0.005  # grasp point on the grip's upper half (body +z)
# Sprung hinges: bending about the strap's width axis is softer than about its thickness.
# Armature keeps the light links' spring/contact dynamics stable at the shared 2 ms step.
BEND_SOFT, BEND_STIFF = 0.01, 0.02  # N m / rad per joint
BEND_DAMP, BEND_ARMATURE = 3e-4, 1e-6
BEND_RANGE = 1.2  # rad; the joint limit is also where a kinked tail counts as ruined

# --- head: a block with a square through-slot, on a strap tab the left hand holds --------
CLEARANCE = 0.00025
SLOT_H = TAIL_R + CLEARANCE  # slot half aperture (square)
SLOT_DEPTH = 0.006
SLOT_WALL = 0.0025
FILLET = 0.0005
TAB_LEN = 0.040
TAB_HALF = (TAB_LEN / 2, 0.0024, 0.0006)
HEAD_GRASP = np.array([-(SLOT_H + SLOT_WALL) - 0.026, 0.0, -SLOT_DEPTH / 2])  # on the tab, 3 cm from the slot

THREAD_LEN = 0.022  # tail length past the slot entrance at which the pawl locks (= success)
PRESENT_POS = np.array([0.0, 0.05, 0.10])  # nominal slot-entrance position when presented
TAIL_BITS = 4  # tail collides with the table and the head, never with itself
HAND_GRASP = np.array([0.0, 0.0, -0.05])  # grasp site in the hand frame (scene.py)

# In-hand rotations (object frame in hand frame), the same in both resets:
# head: a top grasp, the hand yawed 90 deg so the fingers pinch the tab across its width;
# tail: pinched across its width near its end, the fingers 25 deg off the strap's direction (a
# low, pitched grasp of the lying strap). With the strap hanging down, the hand is then out of
# the way and its wrist camera looks down along the tail to the tip and the slot; a plain top
# grasp would leave the fingers horizontal and the camera looking up.
HEAD_IN_HAND = euler_to_quat(0, 0, -np.pi / 2)
TAIL_LYING = axis_angle_to_quat([0, -np.pi / 2, 0])  # grip thickness (body x) up, chain (body -z) along +x
TAIL_IN_HAND = quat_mul(axis_angle_to_quat([np.deg2rad(-25), 0, 0]), euler_to_quat(0, 0, -np.pi / 2))


def _align_quat(v_from, v_to) -> np.ndarray:
    """Smallest rotation taking direction v_from to v_to."""
    a = np.asarray(v_from, float) / np.linalg.norm(v_from)
    b = np.asarray(v_to, float) / np.linalg.norm(v_to)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, np.dot(a, b))
    if s < 1e-9:
        return np.array([1.0, 0, 0, 0]) if angle < 1.0 else axis_angle_to_quat([np.pi, 0, 0])
    return axis_angle_to_quat(axis / s * angle)


class ZipTieEnv(BimanualEnv):
    task_name = "zip_tie"
    instruction = "fasten the zip tie"
    graspables = (Graspable("head", "left"), Graspable("tail", "right"))

    # --- model -------------------------------------------------------------------------------
    def task_xml(self) -> scene.TaskXml:
        # The slot walls reuse the chamfered-hole builder, but as part of a free object (it must
        # rest on the table, which a "fixture" class geom would not).
        slot = recessed_hole_geoms("slot", SLOT_H, SLOT_H, SLOT_DEPTH, SLOT_WALL, FILLET, top=0.0,
                                   rgba="0.92 0.92 0.88 1", floor=False).replace('class="fixture"', 'class="zt_head"')
        tab_x = -(SLOT_H + SLOT_WALL) - TAB_HALF[0]
        chain = ""
        close = ""
        for i in range(N_LINKS):
            r = TIP_R if i == N_LINKS - 1 else TAIL_R
            pos = f"0 0 {-GRIP_HALF[2]}" if i == 0 else f"0 0 {-LINK_LEN}"
            tip = ""
            if i == N_LINKS - 1:
                tip = f'<site name="tail_tip" pos="0 0 {-LINK_LEN}" size="0.0015" rgba="1 0.2 0.2 1" group="3"/>'
            chain += f"""
        <body name="tail_{i}" pos="{pos}">
          <joint name="tail_{i}_a" type="hinge" axis="0 1 0" class="zt_bend" stiffness="{BEND_SOFT}"/>
          <joint name="tail_{i}_b" type="hinge" axis="1 0 0" class="zt_bend" stiffness="{BEND_STIFF}"/>
          <geom name="tail_{i}" type="capsule" class="zt_tail" fromto="0 0 0 0 0 {-LINK_LEN + r}" size="{r}"/>
          {tip}"""
            close += "\n        </body>"
        worldbody = f"""
    <body name="head" pos="-0.1 -0.06 {SLOT_DEPTH}">
      <freejoint name="head_free"/>
      <inertial pos="-0.01 0 {-SLOT_DEPTH / 2}" mass="0.003" diaginertia="2e-7 4e-7 4e-7"/>
      {slot}
      <geom name="head_tab" type="box" class="zt_head" pos="{tab_x} 0 {-SLOT_DEPTH / 2}"
            size="{TAB_HALF[0]} {TAB_HALF[1]} {TAB_HALF[2]}"/>
      <site name="head_grasp" pos="{HEAD_GRASP[0]} {HEAD_GRASP[1]} {HEAD_GRASP[2]}" size="0.002" group="3"/>
      <site name="slot_entrance" pos="0 0 0" size="0.0015" rgba="0 1 0 1" group="3"/>
    </body>
    <body name="tail" pos="0.08 -0.06 {GRIP_HALF[0]}" quat="{' '.join(map(str, TAIL_LYING))}">
      <freejoint name="tail_free"/>
      <!-- A heavier-than-real grip inertia: a weld's stiffness scales with the welded body's
           inertia, and with the true ~3e-8 kg m^2 the hanging chain's spring torque twisted
           the grip ~0.1 rad in the fingers. -->
      <inertial pos="0 0 0" mass="0.002" diaginertia="2e-6 2e-6 2e-6"/>
      <geom name="tail_grip" type="box" class="zt_tail" size="{GRIP_HALF[0]} {GRIP_HALF[1]} {GRIP_HALF[2]}" mass="0"/>
      <site name="tail_grasp" pos="0 0 {GRIP_SITE_Z}" size="0.002" group="3"/>{chain}{close}
    </body>"""
        # One (inactive) pawl weld per link: the pawl locks whichever link is in the slot.
        # Stiff (solref 2x timestep, d ~ 1): a weld's strength scales with the light tail's inertia,
        # and a softer one let a pulling hand drag the locked tail back out.
        pawls = "".join(f'<weld name="pawl_{i}" body1="head" body2="tail_{i}" active="false" solref="0.004 1" '
                        f'solimp="0.99 0.999 0.001"/>' for i in range(N_LINKS))
        equality = (
            '<weld name="head_grasp" body1="left_hand" body2="head" active="false" solref="0.005 1"/>'
            '<weld name="tail_grasp" body1="right_hand" body2="tail" active="false" solref="0.005 1"/>' + pawls
        )
        default = f"""
    <default class="zt_head">
      <geom contype="{scene.OBJECT_BITS}" conaffinity="{scene.FIXTURE_BITS | scene.OBJECT_BITS | TAIL_BITS}"
            solref="{scene.PRECISE_SOLREF}" solimp="{scene.PRECISE_SOLIMP}" margin="0" friction="0.4 0.005 0.0001"
            rgba="0.92 0.92 0.88 1" mass="0"/>
    </default>
    <default class="zt_tail">
      <geom contype="{TAIL_BITS}" conaffinity="{scene.FIXTURE_BITS}" solref="{scene.PRECISE_SOLREF}"
            solimp="{scene.PRECISE_SOLIMP}" margin="0" friction="0.3 0.005 0.0001" rgba="0.95 0.95 0.9 1"
            mass="0.0003"/>
    </default>
    <default class="zt_bend">
      <joint damping="{BEND_DAMP}" armature="{BEND_ARMATURE}" range="{-BEND_RANGE} {BEND_RANGE}" solreflimit="0.01 1"/>
    </default>"""
        return scene.TaskXml(worldbody=worldbody, equality=equality, default=default)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        m = self.model
        self._head_id = m.body("head").id
        self._link_ids = np.array([m.body(f"tail_{i}").id for i in range(N_LINKS)])
        self._tip_site = m.site("tail_tip").id
        self._pawl_eq = np.array([m.equality(f"pawl_{i}").id for i in range(N_LINKS)])
        self._bend_qadr = np.array([m.jnt_qposadr[m.joint(f"tail_{i}_{ab}").id] for i in range(N_LINKS) for ab in "ab"])
        self.locked = False

    def grasp_width(self, body: str) -> float:
        return TAB_HALF[1] if body == "head" else GRIP_HALF[1]  # fingers pinch across the strap width

    # --- resets ------------------------------------------------------------------------------
    def _reset_task(self, setting: str, rng: np.random.Generator) -> None:
        self.locked = False
        self.data.eq_active[self._pawl_eq] = 0
        self.present_pos = PRESENT_POS + np.array([*rng.uniform(-0.015, 0.015, 2), rng.uniform(-0.01, 0.01)])
        if setting == "critical":
            # Where the critical phase starts: head held near the presentation point, slot a few
            # degrees off upright; the tail hangs from the right hand, its tip 2-4 cm above the slot
            # and up to 1.5 cm off.
            head_q = euler_to_quat(*rng.uniform(-0.12, 0.12, 2), rng.uniform(-0.3, 0.3))
            head_pos = self.present_pos + np.array([*rng.uniform(-0.004, 0.004, 2), 0.0])
            self._hold("left", "head", head_pos, head_q, HEAD_IN_HAND, rng)
            tail_q = euler_to_quat(*rng.uniform(-0.08, 0.08, 2), rng.uniform(-0.2, 0.2))
            tip_goal = head_pos + np.array([*rng.uniform(-0.015, 0.015, 2), rng.uniform(0.02, 0.04)])
            tail_pos = tip_goal - quat_rotate(tail_q, [0, 0, -GRIP_HALF[2] - N_LINKS * LINK_LEN])
            self._hold("right", "tail", tail_pos, tail_q, TAIL_IN_HAND, rng)
            # A slightly bent tail (a real strap keeps some curl): the tip rests off the grip axis.
            self.data.qpos[self._bend_qadr] = rng.uniform(-0.03, 0.03, len(self._bend_qadr))
            self.was_grasped = {"head": True, "tail": True}
        else:
            # Both parts lie flat on the table; hands at home.
            head_yaw = rng.uniform(-0.5, 0.5)
            head_xy = np.array([-0.09, -0.04]) + rng.uniform(-0.02, 0.02, 2)
            self.set_free_body_pose("head", [*head_xy, SLOT_DEPTH], euler_to_quat(0, 0, head_yaw))
            # Lying grip: its thickness axis (body x) up, chain (body -z) along +x, rotated by yaw.
            tail_yaw = rng.uniform(-0.4, 0.4)
            lying = quat_mul(euler_to_quat(0, 0, tail_yaw), TAIL_LYING)
            tail_xy = np.array([0.06, -0.06]) + rng.uniform(-0.02, 0.02, 2)
            self.set_free_body_pose("tail", [*tail_xy, GRIP_HALF[0] + 0.0002], lying)
            for s in scene.HAND_SIDES:
                self.set_hand_pose(s, scene.HOME_POS[s])
            self.was_grasped = {"head": False, "tail": False}

    def _hold(self, side, body, obj_pos, obj_quat, in_hand, rng) -> None:
        """Put the hand where it holds `body` at the given pose, with a small in-hand error."""
        err_q = quat_mul(axis_angle_to_quat(rng.uniform(-0.05, 0.05, 3)), in_hand)
        err_q = err_q / np.linalg.norm(err_q)
        hand_q = quat_mul(obj_quat, quat_conj(err_q))
        site = f"{body}_grasp"
        site_local = self.model.site_pos[self.model.site(site).id]
        rel_pos = HAND_GRASP - quat_rotate(err_q, site_local) + rng.uniform(-0.0015, 0.0015, 3)
        hand_pos = obj_pos - quat_rotate(hand_q, rel_pos)
        self.set_hand_pose(side, hand_pos, hand_q)
        self.place_in_hand(body, rel_pos, err_q)

    # --- stepping: the pawl ------------------------------------------------------------------
    def step(self, action):
        out = super().step(action)
        # The pawl: once the tail is threaded far enough, weld the link inside the slot to the
        # head, so it can no longer back out (a real zip tie's ratchet).
        if not self.locked and self._threaded_enough():
            k = self._link_in_slot()
            eq = self._pawl_eq[k]
            hq_inv = quat_conj(self.data.xquat[self._head_id])
            bid = self._link_ids[k]
            self.model.eq_data[eq, 0:3] = 0.0
            self.model.eq_data[eq, 3:6] = quat_rotate(hq_inv, self.data.xpos[bid] - self.data.xpos[self._head_id])
            self.model.eq_data[eq, 6:10] = quat_mul(hq_inv, self.data.xquat[bid])
            self.model.eq_data[eq, 10] = 1.0
            self.data.eq_active[eq] = 1
            self.locked = True
            out[4]["task_state"] = self.task_state()
        return out

    # --- detectors ---------------------------------------------------------------------------
    def tail_polyline(self) -> np.ndarray:
        """Tail centreline from the grip's end to the tip, in the slot frame.

        Slot frame: origin at the entrance centre, z along the slot axis (out of the entrance),
        so a threaded tail runs from z > 0 down through z in (-SLOT_DEPTH, 0).
        """
        pts = np.vstack([self.data.xpos[self._link_ids], self.data.site_xpos[self._tip_site]])
        rot = self.data.xmat[self._head_id].reshape(3, 3)  # head frame -> world
        return (pts - self.data.xpos[self._head_id]) @ rot

    def threading(self) -> tuple[float, bool]:
        """(length of tail past the entrance plane, whether it went in through the aperture).

        Walk from the tip back along the polyline to where it crosses the entrance plane; the
        tail is "through" if that crossing lies inside the slot aperture.
        """
        p = self.tail_polyline()
        above = np.flatnonzero(p[:, 2] >= 0.0)
        if len(above) == 0 or above[-1] == len(p) - 1:
            return 0.0, False  # tip not past the entrance plane (or the whole tail is: not via the slot)
        k = above[-1]  # last point above the plane; the segment k -> k+1 crosses it
        a, b = p[k], p[k + 1]
        c = a + a[2] / (a[2] - b[2]) * (b - a)
        length = np.linalg.norm(b - c) + np.linalg.norm(np.diff(p[k + 1:], axis=0), axis=1).sum()
        inside = abs(c[0]) < SLOT_H + 0.0003 and abs(c[1]) < SLOT_H + 0.0003
        return float(length), bool(inside)

    def _threaded_enough(self) -> bool:
        length, through = self.threading()
        return through and length >= THREAD_LEN and self.is_grasped("head")

    def _link_in_slot(self) -> int:
        """The link whose origin is nearest the slot's mid-depth (where the pawl engages)."""
        p = self.tail_polyline()[:-1]
        return int(np.argmin(np.linalg.norm(p - np.array([0, 0, -SLOT_DEPTH / 2]), axis=1)))

    def tip_in_slot_frame(self) -> np.ndarray:
        return self.tail_polyline()[-1]

    def slot_axis(self) -> np.ndarray:
        return quat_rotate(self.data.xquat[self._head_id], [0, 0, 1.0])

    def is_success(self) -> bool:
        return bool(self.locked or self._threaded_enough())

    def in_critical_phase(self) -> bool:
        tip = self.tip_in_slot_frame()
        return bool(self.is_grasped("head") and self.is_grasped("tail") and np.linalg.norm(tip) < 0.045)

    def task_failure(self) -> str | None:
        for b in ("head", "tail"):
            if self.is_grasped(b):
                self.was_grasped[b] = True
        if any(self.was_grasped[b] and not self.is_grasped(b) for b in ("head", "tail")):
            return "dropped"
        if min(self.body_pos("head")[2], self.site_pos("tail_tip")[2]) < -0.01:
            return "fell"
        # A tail bent against its joint limit above the slot is kinked for good (a real nylon strap
        # creases); the limit is far beyond what a hanging or gently pushed tail reaches.
        if np.max(np.abs(self.data.qpos[self._bend_qadr])) > BEND_RANGE - 0.05:
            return "kinked"
        return None

    def task_state(self) -> dict[str, float]:
        poly = self.tail_polyline()
        tip, root = poly[-1], poly[0]  # root: where the free tail leaves the grip (a tilted tail wedges)
        length, through = self.threading()
        ax = self.slot_axis()  # which way the slot leans, not just how far
        tilt = np.arccos(np.clip(ax[2], -1, 1))
        return {"tip_x": float(tip[0]), "tip_y": float(tip[1]), "tip_z": float(tip[2]),
                "root_x": float(root[0]), "root_y": float(root[1]), "root_z": float(root[2]),
                "threaded": float(length if through else 0.0), "slot_tilt": float(tilt),
                "slot_ax": float(ax[0]), "slot_ay": float(ax[1]), "locked": float(self.locked)}


class ZipTieTeleop(Teleoperator):
    """Grasp both parts, present the slot upright, hang the tip over it, settle, thread, push.

    The tip hangs on a sprung chain, so servoing the hand on the tip's position would pump the
    chain's swing (the hand reacts to a lagging tip). Like a person, the operator instead moves
    the grip and watches where the tip hangs below it: a low-passed grip-to-tip offset.
    """

    def task_reset(self) -> None:
        self.tip_offset = None  # low-passed (tip - tail root), world frame
        self.phase = ""

    def contact_reached(self, env: ZipTieEnv) -> bool:
        return bool(env.tip_in_slot_frame()[2] < 0.002)

    def arm_commands(self, env: ZipTieEnv) -> dict[str, ArmCommand]:
        cmds = {"left": self._left(env), "right": self._right(env)}
        counts = self.stats.extra.setdefault("phase_steps", {})  # steps per phase, for logging
        counts[self.phase] = counts.get(self.phase, 0) + 1
        return cmds

    # --- grasping from the table ---------------------------------------------------------------
    def _grasp(self, env: ZipTieEnv, side: str, body: str, in_hand) -> ArmCommand:
        """Approach along the fingers to the pose that holds `body` as `in_hand`, then close."""
        grasp = env.site_pos(f"{body}_grasp")
        q = quat_mul(env.body_quat(body), quat_conj(in_hand))
        hand_target = grasp - quat_rotate(q, HAND_GRASP)
        back = quat_rotate(q, [0, 0, 1.0])  # from the fingertips towards the wrist
        return self.grasp_command(env, side, body, hand_target, q, back, close_within=0.006)

    def _move_object(self, env: ZipTieEnv, side: str, point_now, point_goal, axis_now, axis_goal, **kw) -> ArmCommand:
        """Hand pose that carries a held object's point and axis to their goals (rigid grasp)."""
        pos, q = env.hand_pose(side)
        q_goal = quat_mul(_align_quat(axis_now, axis_goal), q)
        return ArmCommand(pos=pos + (np.asarray(point_goal) - point_now), quat=q_goal, grip=1.0, **kw)

    # --- left: present the head ------------------------------------------------------------
    def _left(self, env: ZipTieEnv) -> ArmCommand:
        if not env.is_grasped("head"):
            return self._grasp(env, "left", "head", HEAD_IN_HAND)
        entrance = env.site_pos("slot_entrance")
        goal = env.present_pos
        if entrance[2] < goal[2] - 0.03:
            goal = np.array([entrance[0], entrance[1], goal[2]])  # lift clear of the table first
        return self._move_object(env, "left", entrance, goal, env.slot_axis(), [0, 0, 1.0])

    # --- right: tail over the slot, then thread ---------------------------------------------
    def _right(self, env: ZipTieEnv) -> ArmCommand:
        if not env.is_grasped("tail"):
            self.tip_offset = None
            self.phase = "grasp"
            return self._grasp(env, "right", "tail", TAIL_IN_HAND)
        grip_axis = -quat_rotate(env.body_quat("tail"), [0, 0, 1.0])  # grip -> chain direction
        grip = env.site_pos("tail_grasp")
        down = np.array([0, 0, -1.0])
        if np.arccos(np.clip(grip_axis @ down, -1, 1)) > 0.5:
            self.phase = "lift"
            # Just picked up: lift, then turn the grip to hang the tail down, high above the table.
            goal = grip if grip[2] > 0.2 else np.array([grip[0], grip[1], 0.25])
            turn = down if grip[2] > 0.15 else grip_axis
            return self._move_object(env, "right", grip, goal, grip_axis, turn)
        root = env.body_pos("tail_0")  # where the free tail leaves the grip
        raw = env.site_pos("tail_tip") - root
        self.tip_offset = raw if self.tip_offset is None else self.tip_offset + 0.15 * (raw - self.tip_offset)
        swing = np.linalg.norm(raw - self.tip_offset)
        entrance = env.site_pos("slot_entrance")
        head_q = env.body_quat("head")
        tip = env.tip_in_slot_frame()
        _, through = env.threading()
        presented = np.arccos(np.clip(env.slot_axis()[2], -1, 1)) < 0.06 and env.is_grasped("head")

        def tip_to(local_goal, **kw):
            """Move the grip so that the tip, hanging at its usual offset, reaches the goal."""
            world_goal = entrance + quat_rotate(head_q, local_goal)
            return self._move_object(env, "right", root + self.tip_offset, world_goal, grip_axis, down, **kw)

        lateral = np.hypot(tip[0], tip[1])
        if through:
            # In the slot: keep the tail's root straight above the slot (a tilted tail wedges in
            # it) and push down along the slot axis.
            self.phase = "push"
            r = env.tail_polyline()[0]
            goal = entrance + quat_rotate(head_q, [0, 0, r[2] - 0.003])
            return self._move_object(env, "right", root, goal, grip_axis, down, contact=True, speed=0.15)
        if not presented or tip[2] > 0.03:
            # Transport: bring the tip above the slot, high enough to clear the head.
            self.phase = "transport"
            hover = np.array([0, 0, max(0.03, min(tip[2], 0.05))]) if lateral > 0.01 else np.array([0, 0, 0.01])
            return tip_to(hover)
        if tip[2] < 0.0:
            # Missed the slot (tip beside the head or on the rim): lift straight up.
            self.phase = "missed"
            return tip_to(np.array([tip[0], tip[1], 0.01]), contact=True)
        # Above the slot: centre the tip and let its swing settle, then creep down while still
        # correcting sideways; near the mouth commit unless clearly off (hysteresis).
        aligned = (lateral < 0.0015 and swing < 0.0015) or (tip[2] < 0.0035 and lateral < 0.0022)
        self.phase = "descend" if aligned else "align"
        if not aligned:
            return tip_to(np.array([0, 0, np.clip(tip[2], 0.004, 0.008)]), contact=True)
        return tip_to(np.array([0, 0, tip[2] - 0.002]), contact=True)
