"""Charger insertion: plug a two-prong charger into a recessed power-strip socket.

Difficulty (paper Sec. V-A): centimetre-level transport, then millimetre alignment with
poor observability. The socket face sits at the bottom of a 10 mm recess in the strip, so
from the base camera (which sees the strip at a grazing ~33 deg) the front rim hides part
of the slots; in the wrist camera the plug body hides its own prongs and, once close, the
slots under them. Both flat prongs must enter their slots: 0.15 mm clearance per side across
the blade, 0.25 mm along it, 0.5 mm rounded entries, so the entry captures ~0.65 mm across
and ~0.75 mm along the blades; since the prongs are 12.7 mm apart, a yaw error of a few
degrees also puts a prong on the face. At the critical reset the right wrist camera sees the
socket from ~11 cm: 2.4-3.0 mm per pixel at 64 x 64, so the fit is well under a pixel.
Misaligned prongs land on the face and stop, which is what makes an operator (and a policy)
probe: back off, readjust, try again. Each slot has a spring contact (a capsule on a slide,
like the grip contacts of a real outlet) that squeezes the seated blades; success needs both
blades past them *and* a pull-out check (3 N, in a copy of the state with the grasp released)
that their grip holds. Damage: a low-passed contact force on the plug over 60 N, or over 35 N
while the blades press on the face outside the slots, bends the prongs ("bent_prongs").
"""

from __future__ import annotations

import numpy as np

from rlt.envs import scene
from rlt.envs.base import BimanualEnv, Graspable
from rlt.envs.fixtures import in_hand_offset, recessed_hole_geoms
from rlt.envs.geometry import euler_to_quat, quat_conj, quat_mul, quat_rotate, yaw_of
from rlt.envs.teleop import CONTACT_RADIUS, ArmCommand, Teleoperator

# Plug (half sizes, plug frame): a body with two flat blades pointing down (-z), US-style:
# the blades are thin along x, where they are 12.7 mm apart, and wide along y.
PLUG_BX, PLUG_BY, PLUG_BZ = 0.015, 0.013, 0.010
PRONG_HX, PRONG_HY, PRONG_HZ = 0.00075, 0.0032, 0.008
PRONG_X = 0.00635  # each prong's centre at x = +-PRONG_X
TIP_Z = -PLUG_BZ - 2 * PRONG_HZ  # prong tips in the plug frame
# Socket: two slots in a face recessed below the strip's top.
CLEAR_X, CLEAR_Y = 0.00015, 0.00025  # clearance per side across / along the blade
SLOT_HX, SLOT_HY = PRONG_HX + CLEAR_X, PRONG_HY + CLEAR_Y
SLOT_DEPTH = 0.018
FILLET = 0.0005
FACE_Z = 0.035  # socket face height above the table
RECESS = 0.010  # the face lies this far below the strip top (hides it from grazing views)
STRIP_TOP = FACE_Z + RECESS
STRIP_HX, STRIP_HY = 0.07, 0.03
RIM_HX, RIM_HY = PLUG_BX + 0.004, PLUG_BY + 0.004  # recess opening: the plug body fits
HOLE_WALL = 0.006  # wide enough that the two holes' walls overlap between the slots
# Spring contacts: one capsule per slot on a sprung slide, pressing on the blade's face.
SPRING_DEPTH = 0.005  # capsule axis below the face
SPRING_R = 0.0012
SPRING_PROTRUSION = 0.001  # into the slot beyond its wall: more than the 0.8 mm of play, so
# the blade always deflects it (by 0.2-0.6 mm), wherever it sits in the slot
SPRING_K = 8000.0  # N/m, no preload: the capsule rests protruding, so no limit is loaded at rest
# Reflected inertia of the spring mechanism. A light capsule under newtons of force would sink
# into the 1.5 mm blade (soft constraints scale with the body's mass) and can tunnel through it.
SPRING_ARMATURE = 0.3
SEATED_DEPTH = 0.012  # both tips this far below the face (past the springs) = plugged in
# Retention: the seated blades must hold against a pull-out (the springs' grip), checked by
# releasing the grasp in a copy of the state (BimanualEnv.pull_out_holds).
PULL_OUT_N, PULL_OUT_S, PULL_OUT_RISE = 3.0, 0.1, 0.001
# Damage: a low-passed contact force on the plug over BEND_N, or over FACE_N while the blades
# press on the face outside their slots, bends the blades. FACE_N is above the ~30 N of a blocked
# push (a jam, as Ethernet's RIM_N, which says why) and below a full-speed plunge's impact.
BEND_N = 60.0
FACE_N = 35.0
SOCKET_CENTER = np.array([0.10, 0.12])
# The plug is held with its top 5 mm inside the fingers.
PLUG_IN_HAND = np.array([0.0, 0.0, -0.05 - PLUG_BZ + 0.005])
# Full task: the plug stands on two blocks with its prongs hanging in the gap between them.
STAND_TOP = 0.03
STAND_CENTER = np.array([0.04, -0.08])
STAND_GAP, STAND_BLOCK = 0.010, 0.006  # half gap between the blocks, block half width (x)


def _wrap_half_turn(a: float) -> float:
    """Wrap an angle to [-pi/2, pi/2): the two-prong plug is symmetric under a half turn."""
    return float((a + np.pi / 2) % np.pi - np.pi / 2)


class ChargerEnv(BimanualEnv):
    task_name = "charger"
    instruction = "plug the charger into the power strip"
    graspables = (Graspable("plug", "right", squares=True),)
    force_bodies = ("plug",)

    def task_xml(self) -> scene.TaskXml:
        face = "0.72 0.72 0.7 1"  # the recessed face reads as shadowed
        holes = self._shift_holes()
        # The face layer outside the two holes' footprint, then the rim above the face.
        hx_fp = PRONG_X + SLOT_HX + HOLE_WALL  # holes' footprint (half sizes)
        hy_fp = SLOT_HY + HOLE_WALL
        zb = FACE_Z - SLOT_DEPTH - 0.004  # below the slot floors: the strip's solid base
        zf = (FACE_Z + zb) / 2
        hf = (FACE_Z - zb) / 2
        zr = (STRIP_TOP + FACE_Z) / 2
        hr = RECESS / 2
        body = "0.95 0.95 0.93 1"
        spring_x = SLOT_HX + SPRING_R - SPRING_PROTRUSION
        springs = "".join(
            f"""
      <body name="spring{k}" pos="{sx * (PRONG_X + spring_x)} 0 {FACE_Z - SPRING_DEPTH}">
        <joint name="spring{k}" type="slide" axis="{sx} 0 0" range="-0.0003 0.002" stiffness="{SPRING_K}" damping="30"
               armature="{SPRING_ARMATURE}" solreflimit="0.004 1" solimplimit="0.95 0.99 0.0005"/>
        <geom name="spring{k}" type="capsule" class="fixture" fromto="0 {-PRONG_HY} 0 0 {PRONG_HY} 0" size="{SPRING_R}"
              rgba="0.8 0.6 0.2 1" mass="0.003"/>
      </body>"""
            for k, sx in ((0, 1), (1, -1))
        )
        worldbody = f"""
    <body name="strip" pos="{SOCKET_CENTER[0]} {SOCKET_CENTER[1]} 0">
      <geom name="strip_base" type="box" class="fixture" rgba="{body}" pos="0 0 {zb / 2}" size="{STRIP_HX} {STRIP_HY} {zb / 2}"/>
      {holes}
      <geom name="face_y+" type="box" class="fixture" rgba="{face}" pos="0 {(hy_fp + STRIP_HY) / 2} {zf}" size="{STRIP_HX} {(STRIP_HY - hy_fp) / 2} {hf}"/>
      <geom name="face_y-" type="box" class="fixture" rgba="{face}" pos="0 {-(hy_fp + STRIP_HY) / 2} {zf}" size="{STRIP_HX} {(STRIP_HY - hy_fp) / 2} {hf}"/>
      <geom name="face_x+" type="box" class="fixture" rgba="{face}" pos="{(hx_fp + STRIP_HX) / 2} 0 {zf}" size="{(STRIP_HX - hx_fp) / 2} {hy_fp} {hf}"/>
      <geom name="face_x-" type="box" class="fixture" rgba="{face}" pos="{-(hx_fp + STRIP_HX) / 2} 0 {zf}" size="{(STRIP_HX - hx_fp) / 2} {hy_fp} {hf}"/>
      <geom name="rim_y+" type="box" class="fixture" rgba="{body}" pos="0 {(RIM_HY + STRIP_HY) / 2} {zr}" size="{STRIP_HX} {(STRIP_HY - RIM_HY) / 2} {hr}"/>
      <geom name="rim_y-" type="box" class="fixture" rgba="{body}" pos="0 {-(RIM_HY + STRIP_HY) / 2} {zr}" size="{STRIP_HX} {(STRIP_HY - RIM_HY) / 2} {hr}"/>
      <geom name="rim_x+" type="box" class="fixture" rgba="{body}" pos="{(RIM_HX + STRIP_HX) / 2} 0 {zr}" size="{(STRIP_HX - RIM_HX) / 2} {RIM_HY} {hr}"/>
      <geom name="rim_x-" type="box" class="fixture" rgba="{body}" pos="{-(RIM_HX + STRIP_HX) / 2} 0 {zr}" size="{(STRIP_HX - RIM_HX) / 2} {RIM_HY} {hr}"/>
      <geom name="switch" type="box" pos="{STRIP_HX - 0.012} 0 {STRIP_TOP + 0.002}" size="0.007 0.01 0.002" rgba="0.85 0.15 0.1 1" contype="0" conaffinity="0"/>
      <site name="socket_mouth" pos="0 0 {FACE_Z}" size="0.002" rgba="0 1 0 0.5" group="3"/>
      {springs}
    </body>
    <body name="stand" pos="{STAND_CENTER[0]} {STAND_CENTER[1]} 0">
      <geom name="stand+" type="box" class="fixture" pos="{STAND_GAP + STAND_BLOCK} 0 {STAND_TOP / 2}" size="{STAND_BLOCK} 0.012 {STAND_TOP / 2}" rgba="0.4 0.5 0.4 1"/>
      <geom name="stand-" type="box" class="fixture" pos="{-STAND_GAP - STAND_BLOCK} 0 {STAND_TOP / 2}" size="{STAND_BLOCK} 0.012 {STAND_TOP / 2}" rgba="0.4 0.5 0.4 1"/>
    </body>
    <body name="plug" pos="{STAND_CENTER[0]} {STAND_CENTER[1]} {STAND_TOP + PLUG_BZ}">
      <freejoint name="plug_free"/>
      <geom name="plug" type="box" class="object" size="{PLUG_BX} {PLUG_BY} {PLUG_BZ}" rgba="0.12 0.12 0.14 1" mass="0.02"/>
      <geom name="prong0" type="box" class="object" pos="{PRONG_X} 0 {-PLUG_BZ - PRONG_HZ}" size="{PRONG_HX} {PRONG_HY} {PRONG_HZ}" rgba="0.85 0.75 0.4 1" mass="0.001"/>
      <geom name="prong1" type="box" class="object" pos="{-PRONG_X} 0 {-PLUG_BZ - PRONG_HZ}" size="{PRONG_HX} {PRONG_HY} {PRONG_HZ}" rgba="0.85 0.75 0.4 1" mass="0.001"/>
      <geom name="cord" type="capsule" fromto="0 0 {PLUG_BZ} 0 {-0.02} {PLUG_BZ + 0.03}" size="0.003" rgba="0.15 0.15 0.15 1" contype="0" conaffinity="0" mass="0.001"/>
      <site name="plug_grasp" pos="0 0 {PLUG_BZ - 0.005}" size="0.002" group="3"/>
      <site name="prong0_tip" pos="{PRONG_X} 0 {TIP_Z}" size="0.001" group="3"/>
      <site name="prong1_tip" pos="{-PRONG_X} 0 {TIP_Z}" size="0.001" group="3"/>
    </body>"""
        # A hard grasp weld: with MuJoCo's default impedance the weld's give scales with the light
        # plug's mass and inertia, so contact would twist the plug in the hand (any yaw error got
        # corrected) and a blocked plug would slip ~1 cm up the grasp under a sustained push.
        equality = ('<weld name="plug_grasp" body1="right_hand" body2="plug" active="false" '
                    'solref="0.004 1" solimp="0.99 0.999 0.001"/>')
        return scene.TaskXml(worldbody=worldbody, equality=equality)

    @staticmethod
    def _shift_holes() -> str:
        """The two slots: `recessed_hole_geoms` builds a hole at the origin; shift each to its prong."""
        out = []
        for k, sx in ((0, 1), (1, -1)):
            xml = recessed_hole_geoms(f"slot{k}", SLOT_HX, SLOT_HY, SLOT_DEPTH, HOLE_WALL, FILLET, top=FACE_Z,
                                      rgba="0.72 0.72 0.7 1")
            # Wrap in a frame so the hole's local coordinates stay those of the fixture builder.
            out.append(f'<frame pos="{sx * PRONG_X} 0 0">{xml}</frame>')
        return "\n".join(out)

    def grasp_width(self, body: str) -> float:
        return PLUG_BX  # fingers rest on the plug body's sides (visual only)

    def _reset_task(self, setting: str, rng: np.random.Generator) -> None:
        m = self.model
        self.socket_xy = SOCKET_CENTER + rng.uniform(-0.02, 0.02, 2)
        self.socket_yaw = rng.uniform(-0.25, 0.25)
        m.body_pos[m.body("strip").id, :2] = self.socket_xy
        self._success_cache = (-1, False)
        m.body_quat[m.body("strip").id] = euler_to_quat(0, 0, self.socket_yaw)
        self.set_hand_pose("left", scene.HOME_POS["left"])
        if setting == "critical":
            # Where the critical phase starts: plug held 3-5 cm above the face, up to 1.5 cm off.
            # The yaw error reaches past what the hand's compliance corrects on contact (~0.2 rad).
            q = euler_to_quat(*rng.uniform(-0.04, 0.04, 2), self.socket_yaw + rng.uniform(-0.25, 0.25))
            in_hand = PLUG_IN_HAND + in_hand_offset(rng, PLUG_BY)  # square in the hand, as the jaws leave it
            mouth = np.array([*self.socket_xy, FACE_Z])
            tip_target = mouth + np.array([*rng.uniform(-0.015, 0.015, 2), rng.uniform(0.03, 0.05)])
            hand_pos = tip_target - quat_rotate(q, in_hand + np.array([0, 0, TIP_Z]))
            self.set_hand_pose("right", hand_pos, q)
            self.place_in_hand("plug", in_hand)
            self.was_grasped = True
        else:
            stand_xy = STAND_CENTER + rng.uniform(-0.02, 0.02, 2)
            stand_q = euler_to_quat(0, 0, rng.uniform(-0.5, 0.5))
            m.body_pos[m.body("stand").id, :2] = stand_xy
            m.body_quat[m.body("stand").id] = stand_q
            self.set_free_body_pose("plug", [*stand_xy, STAND_TOP + PLUG_BZ], stand_q)
            self.set_hand_pose("right", scene.HOME_POS["right"])
            self.was_grasped = False

    # --- detectors -------------------------------------------------------------------------
    def to_socket(self, world_pos) -> np.ndarray:
        """A world point in the socket frame (origin at the face centre, z up, x across the slots)."""
        c, s = np.cos(self.socket_yaw), np.sin(self.socket_yaw)
        d = np.asarray(world_pos) - np.array([*self.socket_xy, FACE_Z])
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])

    def prong_tips(self) -> np.ndarray:
        """Both prong tips in the socket frame, shape (2, 3)."""
        return np.stack([self.to_socket(self.site_pos(f"prong{k}_tip")) for k in (0, 1)])

    def tips_in_slots(self) -> bool:
        """Each tip lies inside a slot's opening (x = +-PRONG_X, its half-sizes), in plan view."""
        t = self.prong_tips()
        dx = np.minimum(np.abs(t[:, 0] - PRONG_X), np.abs(t[:, 0] + PRONG_X))
        return bool(np.all(dx < SLOT_HX) and np.all(np.abs(t[:, 1]) < SLOT_HY))

    def is_success(self) -> bool:
        # Both tips deep in the face *and* inside slot openings (no credit beside the strip);
        # the tips are 12.7 mm apart, so they are necessarily in different slots. Then the
        # springs must grip them: a plug that is deep but loose does not count.
        if self._success_cache[0] == self.step_count:
            return self._success_cache[1]
        ok = bool(np.all(self.prong_tips()[:, 2] < -SEATED_DEPTH) and self.tips_in_slots()
                  and self.pull_out_holds("plug", "prong0_tip", PULL_OUT_N, PULL_OUT_S, PULL_OUT_RISE))
        self._success_cache = (self.step_count, ok)
        return ok

    def damage_check(self) -> str | None:
        if self.part_force_peak > BEND_N:
            return "bent_prongs"
        t = self.prong_tips()
        on_face = (np.all(np.abs(t[:, 0]) < RIM_HX) and np.all(np.abs(t[:, 1]) < RIM_HY)
                   and -0.002 < t[:, 2].max() < 0.0005)
        if on_face and not self.tips_in_slots() and self.part_force_peak > FACE_N:
            return "bent_prongs"  # pressed on the face, misaligned
        return None

    def in_critical_phase(self) -> bool:
        mid = self.prong_tips().mean(axis=0)
        return bool(self.is_grasped("plug") and np.hypot(mid[0], mid[1]) < 0.025 and mid[2] < 0.055)

    def task_failure(self) -> str | None:
        if self.is_grasped("plug"):
            self.was_grasped = True
        if self.was_grasped and not self.is_grasped("plug") and not self.is_success():
            return "dropped"
        # A plug knocked over before the grasp cannot be picked up from above again.
        up = quat_rotate(self.body_quat("plug"), [0.0, 0.0, 1.0])[2]
        if not self.is_grasped("plug") and up < 0.7:
            return "toppled"
        if self.body_pos("plug")[2] < 0.0:
            return "fell"
        return None

    def task_state(self) -> dict[str, float]:
        t = self.prong_tips()
        mid = t.mean(axis=0)
        yaw = _wrap_half_turn(yaw_of(self.body_quat("plug")) - self.socket_yaw)
        return {"tip_x": float(mid[0]), "tip_y": float(mid[1]), "tip_depth": float(-t[:, 2].max()),
                "yaw_error": yaw, "in_slots": float(self.tips_in_slots())}


class ChargerTeleop(Teleoperator):
    """Grasp, carry over the strip, align above the socket, descend, push past the springs.

    Like a human who cannot see the prongs well, it aims at the socket with a perception
    error (a few tenths of a mm to ~1 mm, and ~1 deg of yaw) drawn per attempt; when the
    prongs land on the face instead of the slots it backs off, looks again (a smaller
    error) and retries. Those retreats, the slow final approach and the dwell to settle
    before descending are the hesitation a faster policy can remove.
    """

    AIM_STD_XY = 0.0010  # first-attempt aim error (m, per axis)
    AIM_STD_YAW = 0.03  # rad
    AIM_SHRINK = 0.55  # each retry looks more carefully
    TRANSPORT_Z = 0.045  # tips this high above the face while carrying
    HOVER_Z = 0.02  # coarse alignment height above the face
    ALIGN_Z = 0.006  # fine alignment height (prongs inside the recess, above the face)
    SETTLE_STEPS = 10  # steps held aligned before committing to the descent
    DESCENT_SPEED = 0.1  # fraction of the max delta on the final descent
    FUNNEL = 4.0  # alignment height (m) per m of lateral error above ALIGN_Z

    def task_reset(self) -> None:
        self.misses = 0
        self.stall = 0
        self.pushing = 0
        self.settled = 0
        self.committed = False  # aligned and descending
        self._sample_aim()

    def _sample_aim(self) -> None:
        k = self.AIM_SHRINK ** self.misses
        self.aim_xy = self.rng.normal(0.0, self.AIM_STD_XY * k, 2)  # socket frame
        self.aim_yaw = float(self.rng.normal(0.0, self.AIM_STD_YAW * k))

    def contact_reached(self, env: ChargerEnv) -> bool:
        tips = env.prong_tips()
        return bool(tips[:, 2].max() < 0.0005 and np.hypot(*tips.mean(axis=0)[:2]) < CONTACT_RADIUS)

    def _hand_target(self, env: ChargerEnv, tip_socket, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose that puts the prong-tip midpoint at `tip_socket` (socket frame), upright at `yaw`.

        Uses the grasp weld's stored hand-to-plug transform, so in-hand offsets are accounted for.
        """
        eq = env._grasp_eq["plug"]
        rel_pos, rel_quat = env.model.eq_data[eq, 3:6], env.model.eq_data[eq, 6:10]
        c, s = np.cos(env.socket_yaw), np.sin(env.socket_yaw)
        tip_world = np.array([*env.socket_xy, FACE_Z]) + np.array(
            [c * tip_socket[0] - s * tip_socket[1], s * tip_socket[0] + c * tip_socket[1], tip_socket[2]])
        plug_q = euler_to_quat(0, 0, yaw)
        hand_q = quat_mul(plug_q, quat_conj(rel_quat))
        return tip_world - quat_rotate(hand_q, rel_pos + quat_rotate(rel_quat, [0, 0, TIP_Z])), hand_q

    def _plug_speed(self, env: ChargerEnv) -> np.ndarray:
        dof = env.model.jnt_dofadr[env.model.joint("plug_free").id]
        return env.data.qvel[dof : dof + 3]

    def arm_commands(self, env: ChargerEnv) -> dict[str, ArmCommand]:
        left = ArmCommand(pos=np.array(scene.HOME_POS["left"]), quat=np.array([1.0, 0, 0, 0]))
        if not env.is_grasped("plug"):
            return {"left": left, "right": self._grasp_command(env)}
        tips = env.prong_tips()
        mid = tips.mean(axis=0)
        shallow = tips[:, 2].max()  # the prong that is least deep
        plug_yaw = yaw_of(env.body_quat("plug"))
        yaw_rel = _wrap_half_turn(plug_yaw - env.socket_yaw)
        base_yaw = plug_yaw - yaw_rel  # the socket yaw on the plug's side of the half-turn symmetry
        inserted = shallow < -0.0015 and env.tips_in_slots()
        if inserted:
            return {"left": left, "right": self._push_command(env, base_yaw)}
        self.pushing = 0
        lateral = np.hypot(mid[0], mid[1])
        if lateral > 0.02:
            # Transport: lift clear of the stand first, then carry over the socket.
            z = self.TRANSPORT_Z
            xy = mid[:2] if mid[2] < z - 0.01 else np.zeros(2)
            pos, q = self._hand_target(env, [*xy, z], base_yaw)
            return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=mid[2] < 0.03)}
        aim = np.array([*self.aim_xy, 0.0])
        err_xy = np.linalg.norm(mid[:2] - self.aim_xy)
        err_yaw = abs(yaw_rel - self.aim_yaw)
        # Hand noise jitters the plug by ~0.4 mm a step: "aligned" is judged at that resolution.
        aligned = err_xy < 0.001 and err_yaw < 0.03
        if self.committed and (err_xy > 0.0025 or shallow > self.ALIGN_Z + 0.004):
            self.committed = False  # drifted off, or backed off by a probe: align again first
        if not self.committed and shallow > 0.002:
            # Above the face: align laterally before going lower (a diagonal move at contact
            # speed starves the lateral correction), then hold it a moment before committing.
            self.stall = 0
            self.settled = self.settled + 1 if aligned else 0
            self.committed = self.settled >= self.SETTLE_STEPS
            if not self.committed:
                # A funnel (as Ethernet's operator): the height grows with the lateral error, so it
                # aligns as it comes down; a step at 2 mm, as before, left the descent to a hidden
                # threshold (its aim error) that a cloned policy cannot see.
                z = min(self.HOVER_Z, self.ALIGN_Z + self.FUNNEL * err_xy)
                pos, q = self._hand_target(env, aim + np.array([0, 0, z]), base_yaw + self.aim_yaw)
                return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=True)}
        # Descend onto the socket, slowly. The target leads the prongs by a few mm only: the
        # grasp weld yields, so a target far below a blocked plug would build up a large force.
        depth_target = max(-SEATED_DEPTH - 0.004, shallow - 0.003)
        pos, q = self._hand_target(env, aim + np.array([0, 0, depth_target]), base_yaw + self.aim_yaw)
        if shallow < 0.003 and not self.retreat_left and not self.pause_left:
            # Prongs on the face but not in: they missed the slots (or jammed). Back off, look again.
            self.stall = 0 if self._plug_speed(env)[2] < -0.004 else self.stall + 1
            if self.stall > 12:
                self._miss()
        return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=True, speed=self.DESCENT_SPEED)}

    def _servo(self, env: BimanualEnv, side: str, cmd: ArmCommand, critical: bool) -> np.ndarray:
        """The base servo, but with the lateral and vertical speed limits applied separately.

        A human steering a plug down keeps correcting sideways drift; with one speed limit on
        the 3-D error a long vertical move would leave the lateral correction to the noise.
        """
        a = super()._servo(env, side, cmd, critical)
        if cmd.pos is not None:
            cfg = self.config
            speed = cmd.speed if cmd.speed is not None else (
                cfg.contact_speed if (critical or cmd.contact) else cfg.free_speed)
            pos, _ = env.target_pose(side)
            d = cfg.gain * (np.asarray(cmd.pos) - pos) / env.config.max_dpos
            # Sideways corrections never slower than the contact speed, even on a slow descent,
            # or the drifting bias of the hand noise would win.
            lat = max(speed, cfg.contact_speed)
            n_xy = np.linalg.norm(d[:2])
            a[:2] = d[:2] if n_xy <= lat else d[:2] / n_xy * lat
            a[2] = np.clip(d[2], -speed, speed)
        return a

    def _miss(self) -> None:
        self.misses += 1
        self.stall = 0
        self.settled = 0
        self.committed = False
        self.stats.retreats += 1
        self.stats.extra["misses"] = self.misses
        self.retreat_left = int(self.rng.integers(10, 18))
        self.retreat_dir = {}
        self._sample_aim()

    def _push_command(self, env: ChargerEnv, base_yaw: float) -> ArmCommand:
        """In the slots: follow them (a human feels the fit) and push; push hard when stalled."""
        self.settled = 0
        depth_target = max(-SEATED_DEPTH - 0.004, env.prong_tips()[:, 2].max() - 0.004)
        pos, q = self._hand_target(env, [0.0, 0.0, depth_target], base_yaw)
        moving = self._plug_speed(env)[2] < -0.004
        self.stall = 0 if moving else self.stall + 1
        if self.stall > 15 and self.pushing == 0:
            self.pushing = 25
        speed = None
        if self.pushing > 0:
            # Firmer, but not a slam: the hand drive is stiff (~100 N per mm of lead).
            self.pushing -= 1
            speed = 0.35
        return ArmCommand(pos=pos, quat=q, grip=1.0, contact=True, speed=speed)

    def _grasp_command(self, env: ChargerEnv) -> ArmCommand:
        """Approach the plug from above with open fingers, close when the grasp site is reached."""
        hand_q = euler_to_quat(0, 0, yaw_of(env.body_quat("plug")))
        hand_target = env.site_pos("plug_grasp") + np.array([0, 0, 0.05])
        return self.grasp_command(env, "right", "plug", hand_target, hand_q, (0, 0, 1), close_within=0.006)
