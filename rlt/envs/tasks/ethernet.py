"""Ethernet insertion: push an 8P8C-like connector into a recessed port until its latch clicks.

Difficulty (paper Sec. V-A), as a real port has it:
- a tight fit: 0.15 mm clearance per side and a 0.4 mm rounded lead-in, so by its geometry the
  entry captures about +-0.55 mm laterally and a couple of degrees of yaw (the section is
  12 x 8 mm: a yaw error of delta moves the corners by ~4 mm x delta). At the critical phase the
  right wrist camera sees the mouth from ~10 cm: 2.1-2.8 mm per pixel at 64 x 64 (camera
  geometry at 20 critical resets; ~0.6 mm at 256): the capture is a fraction of a pixel, so the
  last millimetre needs the compliance and probing a person uses;
- a latch detent: a spring-loaded capsule (5 N preload) protrudes into the port; the plug's
  side has a notch it clicks into at the seated depth. Passing it takes a decisive push of
  ~10-20 N; once clicked, the plug resists a pull-out (the success check releases the grasp in
  a copy of the state and pulls with `PULL_OUT_N` for `PULL_OUT_S`: a plug that is deep but
  not latched comes out and does not count);
- damage: the hand's drive is capped at tens of newtons (scene.F_CAP), but impacts and pushes
  on the housing are not free. A low-passed contact force on the plug over `CRACK_N` breaks the
  latch ("cracked_latch"); pressing the plug on the rim or the housing, misaligned, over `RIM_N`
  bends its contacts ("bent_pins"). A blind full-speed plunge does one or the other.
"""

from __future__ import annotations

import numpy as np

from rlt.envs import scene
from rlt.envs.base import BimanualEnv, Graspable
from rlt.envs.fixtures import in_hand_offset, recessed_hole_geoms
from rlt.envs.geometry import euler_to_quat, quat_rotate, yaw_of
from rlt.envs.teleop import CONTACT_RADIUS, ArmCommand, Teleoperator

# Connector section (half sizes) and port clearance.
PLUG_HX, PLUG_HY, PLUG_HZ = 0.006, 0.004, 0.012
CLEARANCE = 0.00015
FILLET = 0.0004
PORT_TOP = 0.05  # port opening height above the table
SEATED_DEPTH = 0.014  # plug tip this far below the port top = fully home, the latch in its notch
PORT_DEPTH = SEATED_DEPTH + 0.0003  # the floor stops the plug just past the click
LATCH_DEPTH = 0.007  # latch axis below the port top
LATCH_R = 0.0015
LATCH_PROTRUSION = 0.0007  # into the port beyond its +y wall
LATCH_PRELOAD = 5.0  # N, spring force at rest (against its stop)
LATCH_K = 3000.0  # N/m
NOTCH_DEPTH = 0.0008  # into the plug's +y face: deeper than the protrusion, so a clicked latch rests on its stop
NOTCH_HALF = LATCH_R + 0.0003
NOTCH_Z = -PLUG_HZ + (SEATED_DEPTH - LATCH_DEPTH)  # notch centre in the plug frame: on the latch when seated
PULL_OUT_N, PULL_OUT_S = 4.0, 0.1
PULL_OUT_PLAY = 0.0025  # how far a latched plug may rise under the pull-out force
CRACK_N = 60.0
# Above the ~30 N that a blocked push saturates at (the drive's lead cap, docs/tasks.md), below the
# impact of a full-speed plunge: a misaligned press is a jam to back off from, not damage (the paper's
# RLT "applies pressure and wiggles the connector" on a missed first try). At 20 N an open-loop
# chunk that met the rim bent the pins before it ended (benchmarks/bc_ceiling.py, issue 18).
RIM_N = 35.0
PORT_CENTER = np.array([0.12, 0.10])
# The plug is held with its top 5 mm inside the fingers: tip 7.4 cm below the hand origin.
PLUG_IN_HAND = np.array([0.0, 0.0, -0.05 - PLUG_HZ + 0.005])
STAND_TOP = 0.03  # full-task: the plug stands on a small block, so it can be grasped from above
STAND_XY = np.array([-0.02, -0.08])  # the block's nominal place (the full-task reset moves it +-2 cm)
# Share of critical-phase resets that start where the full task hands over (see _reset_task).
HANDOVER_SHARE = 0.5


class EthernetEnv(BimanualEnv):
    task_name = "ethernet"
    instruction = "insert the ethernet cable into the port"
    graspables = (Graspable("plug", "right", squares=True),)
    force_bodies = ("plug",)

    def task_xml(self) -> scene.TaskXml:
        hole = recessed_hole_geoms("port", PLUG_HX + CLEARANCE, PLUG_HY + CLEARANCE, PORT_DEPTH, 0.008, FILLET,
                                   top=PORT_TOP, rgba="0.9 0.88 0.8 1")
        latch_y = PLUG_HY + CLEARANCE + LATCH_R - LATCH_PROTRUSION
        wx = PLUG_HX + CLEARANCE + 0.008
        # The plug's +y face: a notch between a lower and an upper land, over the core box.
        core_hy = PLUG_HY - NOTCH_DEPTH / 2
        land_y = PLUG_HY - NOTCH_DEPTH / 2
        lo_top, hi_bot = NOTCH_Z - NOTCH_HALF, NOTCH_Z + NOTCH_HALF
        lands = (
            f'<geom name="plug_land_lo" type="box" class="object" rgba="0.1 0.45 0.85 1" mass="0.001" '
            f'pos="0 {land_y} {(-PLUG_HZ + lo_top) / 2}" size="{PLUG_HX} {NOTCH_DEPTH / 2} {(lo_top + PLUG_HZ) / 2}"/>'
            f'<geom name="plug_land_hi" type="box" class="object" rgba="0.1 0.45 0.85 1" mass="0.001" '
            f'pos="0 {land_y} {(hi_bot + PLUG_HZ) / 2}" size="{PLUG_HX} {NOTCH_DEPTH / 2} {(PLUG_HZ - hi_bot) / 2}"/>'
        )
        worldbody = f"""
    <body name="port" pos="{PORT_CENTER[0]} {PORT_CENTER[1]} 0">
      <geom name="port_base" type="box" class="fixture" rgba="0.3 0.3 0.35 1"
            pos="0 0 {(PORT_TOP - PORT_DEPTH - 0.004) / 2}" size="{wx + 0.01} {wx} {(PORT_TOP - PORT_DEPTH - 0.004) / 2}"/>
      {hole}
      <site name="port_mouth" pos="0 0 {PORT_TOP}" size="0.002" rgba="0 1 0 0.5" group="3"/>
      <body name="latch" pos="0 {latch_y} {PORT_TOP - LATCH_DEPTH}">
        <!-- Rests against its stop at q = 0 with LATCH_PRELOAD; a plug's land pushes it out (q > 0).
             Low friction (a smooth plastic tab): the contact normal on the land's edge is ~30 deg
             off vertical, inside a 0.6 friction cone, so a high friction would jam instead of click.
             The armature keeps the spring stable at the 2 ms timestep. -->
        <joint name="latch" type="slide" axis="0 1 0" range="0 0.002" stiffness="{LATCH_K}"
               springref="{-LATCH_PRELOAD / LATCH_K}" damping="5" armature="0.05" solreflimit="0.004 1"/>
        <geom name="latch" type="capsule" class="fixture" fromto="{-PLUG_HX} 0 0 {PLUG_HX} 0 0" size="{LATCH_R}"
              rgba="0.9 0.6 0.1 1" mass="0.005" friction="0.15 0.005 0.0001"/>
      </body>
    </body>
    <body name="stand" pos="-0.02 -0.08 0">
      <geom name="stand" type="box" class="fixture" pos="0 0 {STAND_TOP / 2}" size="0.012 0.012 {STAND_TOP / 2}" rgba="0.4 0.5 0.4 1"/>
    </body>
    <body name="plug" pos="-0.02 -0.08 {STAND_TOP + PLUG_HZ}">
      <freejoint name="plug_free"/>
      <geom name="plug" type="box" class="object" pos="0 {-NOTCH_DEPTH / 2} 0" size="{PLUG_HX} {core_hy} {PLUG_HZ}" rgba="0.1 0.45 0.85 1" mass="0.02"/>
      {lands}
      <geom name="cable" type="capsule" fromto="0 0 {PLUG_HZ} 0 0 {PLUG_HZ + 0.03}" size="0.003" rgba="0.2 0.4 0.9 1" contype="0" conaffinity="0" mass="0.001"/>
      <site name="plug_grasp" pos="0 0 {PLUG_HZ - 0.005}" size="0.002" group="3"/>
      <site name="plug_tip" pos="0 0 {-PLUG_HZ}" size="0.002" group="3"/>
    </body>"""
        equality = '<weld name="plug_grasp" body1="right_hand" body2="plug" active="false" solref="0.005 1" solimp="0.99 0.999 0.001"/>'
        return scene.TaskXml(worldbody=worldbody, equality=equality)

    def grasp_width(self, body: str) -> float:
        return PLUG_HX  # fingers rest on the plug's sides (visual only)

    def _reset_task(self, setting: str, rng: np.random.Generator) -> None:
        m = self.model
        self.port_xy = PORT_CENTER + rng.uniform(-0.02, 0.02, 2)
        self.port_yaw = rng.uniform(-0.3, 0.3)
        m.body_pos[m.body("port").id, :2] = self.port_xy
        m.body_quat[m.body("port").id] = euler_to_quat(0, 0, self.port_yaw)
        self.set_hand_pose("left", scene.HOME_POS["left"])
        self._success_cache = (-1, False)
        if setting == "critical":
            # Where the critical phase starts. Half the resets hold the plug 3-5 cm above the port,
            # up to 1.5 cm off; a careful operator then takes a few hundred steps to seat it. The
            # other half start where the full task hands over: the operator and a VLA alike reach
            # the detector's 25 mm edge from the block's side, 12-20 mm above the mouth, and a VLA's
            # grasps leave the plug up to 8 mm lower / 4.5 mm higher in the hand (docs/findings.md,
            # 2026-12-24: from such starts a VLA trained on the first kind alone seated 14/50
            # against 31/50). The yaw reaches as far as a VLA's hand-overs do (up to 23 deg).
            yaw = self.port_yaw + rng.uniform(-0.4, 0.4)
            tilt = rng.uniform(-0.05, 0.05, 2)
            q = euler_to_quat(tilt[0], tilt[1], yaw)
            if rng.random() < HANDOVER_SHARE:
                toward = STAND_XY - self.port_xy
                bearing = np.arctan2(toward[1], toward[0]) + rng.uniform(-0.5, 0.5)
                offset = rng.uniform(0.020, 0.0245) * np.array([np.cos(bearing), np.sin(bearing)])
                height, depth = rng.uniform(0.012, 0.020), (-0.008, 0.0045)
            else:
                offset, height, depth = rng.uniform(-0.015, 0.015, 2), rng.uniform(0.03, 0.05), (-0.004, 0.002)
            tip_target = np.array([*self.port_xy + offset, PORT_TOP + height])
            hand_pos = tip_target - quat_rotate(q, PLUG_IN_HAND + np.array([0, 0, -PLUG_HZ]))
            self.set_hand_pose("right", hand_pos, q)
            self.place_in_hand("plug", PLUG_IN_HAND + in_hand_offset(rng, PLUG_HY, depth))
            self.was_grasped = True
        else:
            stand_xy = STAND_XY + rng.uniform(-0.02, 0.02, 2)
            m.body_pos[m.body("stand").id, :2] = stand_xy
            plug_yaw = rng.uniform(-0.5, 0.5)
            self.set_free_body_pose("plug", [*stand_xy, STAND_TOP + PLUG_HZ], euler_to_quat(0, 0, plug_yaw))
            self.set_hand_pose("right", scene.HOME_POS["right"])
            self.was_grasped = False

    # --- detectors -------------------------------------------------------------------------
    def plug_tip_in_port(self) -> np.ndarray:
        """Plug tip position in the port frame (z = 0 at the port mouth, negative = inside)."""
        tip = self.site_pos("plug_tip")
        mouth = self.site_pos("port_mouth")
        c, s = np.cos(-self.port_yaw), np.sin(-self.port_yaw)
        d = tip - mouth
        return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])

    def _seated(self) -> bool:
        p = self.plug_tip_in_port()
        return bool(p[2] < -(SEATED_DEPTH - 0.0005) and abs(p[0]) < PLUG_HX and abs(p[1]) < PLUG_HY)

    def is_success(self) -> bool:
        if self._success_cache[0] == self.step_count:
            return self._success_cache[1]
        # A latched plug rises by the notch's play (~1.5 mm) and stops; an unlatched one comes out.
        ok = self._seated() and self.pull_out_holds("plug", "plug_tip", PULL_OUT_N, PULL_OUT_S, PULL_OUT_PLAY)
        self._success_cache = (self.step_count, ok)
        return ok

    def in_critical_phase(self) -> bool:
        p = self.plug_tip_in_port()
        return bool(self.is_grasped("plug") and np.hypot(p[0], p[1]) < 0.025 and p[2] < 0.055)

    def yaw_error(self) -> float:
        """The plug's yaw relative to the port's, wrapped to [-pi, pi) (rad)."""
        return float((yaw_of(self.body_quat("plug")) - self.port_yaw + np.pi) % (2 * np.pi) - np.pi)

    def damage_check(self) -> str | None:
        if self.part_force_peak > CRACK_N:
            return "cracked_latch"
        p = self.plug_tip_in_port()
        # Outside the opening (beyond the lead-in) with the tip at the mouth: on the rim or housing.
        yaw = self.yaw_error()
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        outside = (abs(p[0]) + PLUG_HX * c + PLUG_HY * s > PLUG_HX + CLEARANCE + FILLET
                   or abs(p[1]) + PLUG_HX * s + PLUG_HY * c > PLUG_HY + CLEARANCE + FILLET)
        if outside and -0.002 < p[2] < 0.002 and self.part_force_peak > RIM_N:
            return "bent_pins"
        return None

    def task_failure(self) -> str | None:
        if self.is_grasped("plug"):
            self.was_grasped = True
        if self.was_grasped and not self.is_grasped("plug") and not self.is_success():
            return "dropped"
        if self.site_pos("plug_tip")[2] < -0.01:
            return "fell"
        return None

    def task_state(self) -> dict[str, float]:
        p = self.plug_tip_in_port()
        return {"tip_x": float(p[0]), "tip_y": float(p[1]), "tip_depth": float(-p[2]),
                "yaw_error": self.yaw_error(),
                "latch": float(self.data.qpos[self.model.jnt_qposadr[self.model.joint("latch").id]])}


UP = np.array([0.0, 0.0, 1.0])


class EthernetTeleop(Teleoperator):
    """Grasp, carry above the port, align position and yaw, press in gently, then push through
    the latch. Like a person it feels the plug stop: stopped on the rim it backs off and
    re-aligns; stopped on the latch it gives one decisive push."""

    ALIGN_TOL = 0.0003  # m: lateral error at which it starts into the mouth
    YAW_TOL = 0.02  # rad
    GENTLE = 0.0015  # m: how far below the plug it aims while sliding in (~9 N if blocked)
    PUSH = 0.0035  # m: the decisive push on the latch (~21 N)
    FINE_SPEED = 0.1  # fraction of the max step for the final alignment over the mouth
    FUNNEL = 4.0  # hover height (m) per m of lateral error above the mouth

    def task_reset(self) -> None:
        self.stall = 0
        self.pushing = 0
        self.backoff = 0

    def _hand_pose_for_tip(self, env: EthernetEnv, tip_xyz) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose putting the plug tip at `tip_xyz`, the plug aligned with the port."""
        q = euler_to_quat(0, 0, env.port_yaw)
        plug_center = np.asarray(tip_xyz) + quat_rotate(q, np.array([0, 0, PLUG_HZ]))
        return env.hand_pose_for_object("plug", plug_center, q)

    def contact_reached(self, env: EthernetEnv) -> bool:
        p = env.plug_tip_in_port()
        return bool(p[2] < 0.003 and np.hypot(p[0], p[1]) < CONTACT_RADIUS)

    def arm_commands(self, env: EthernetEnv) -> dict[str, ArmCommand]:
        left = ArmCommand(pos=np.array(scene.HOME_POS["left"]), quat=np.array([1.0, 0, 0, 0]))
        mouth = np.array([*env.port_xy, PORT_TOP])
        if not env.is_grasped("plug"):
            hand_target = env.site_pos("plug_grasp") + np.array([0, 0, 0.05])
            return {"left": left, "right": self.grasp_command(env, "right", "plug", hand_target, env.body_quat("plug"),
                                                              (0, 0, 1), close_within=0.004)}
        p = env.plug_tip_in_port()
        lateral = np.hypot(p[0], p[1])
        moving = np.linalg.norm(env.data.qvel[env.model.jnt_dofadr[env.model.joint("plug_free").id]:][:3]) > 0.003
        self.stall = 0 if moving else self.stall + 1
        aligned = lateral < self.ALIGN_TOL and abs(env.yaw_error()) < self.YAW_TOL
        if self.backoff > 0:
            # Felt the plug stop on the rim: lift off it, then realign.
            self.backoff -= 1
            pos, q = self._hand_pose_for_tip(env, mouth + np.array([0, 0, 0.004]))
            return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=True)}
        in_mouth = p[2] < -0.001 and lateral < 0.002
        if not in_mouth and not (aligned and p[2] < 0.003):
            # Above the mouth: a funnel, the hover height grows with the lateral error (2 cm up when
            # far off, 1.5 mm when aligned), so it aligns as it comes down and is never low while off.
            hover = min(0.02, 0.0015 + self.FUNNEL * lateral)
            pos, q = self._hand_pose_for_tip(env, mouth + np.array([0, 0, hover]))
            if p[2] < 0.001 and self.stall > 5:
                self.backoff, self.stall = 10, 0
            fine = p[2] < 0.01 and lateral < 0.004  # the last millimetres: slow and careful
            # A probe backs off up, off the port: the hover point can lie above the tip, and
            # backing off from it would push the plug down onto the rim (8 of 32 probes did).
            return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=p[2] < 0.03,
                                                      speed=self.FINE_SPEED if fine else None, away=UP)}
        # In the mouth (or aligned at it): aim just below the plug, so that a jam presses gently.
        depth = -p[2]
        if self.stall > 15 and self.pushing == 0 and depth > 0.002:
            self.pushing = 25  # stopped on the latch: one decisive push
        if self.pushing > 0:
            self.pushing -= 1
            goal = depth + self.PUSH
        else:
            if self.stall > 20 and depth <= 0.002:
                self.backoff, self.stall = 10, 0  # jammed at the entry: back off and realign
            goal = depth + self.GENTLE
        goal = min(goal, SEATED_DEPTH + self.PUSH)
        pos, q = self._hand_pose_for_tip(env, mouth - np.array([0, 0, goal]))
        return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=True, speed=1.0)}
