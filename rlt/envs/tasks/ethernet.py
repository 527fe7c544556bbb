"""Ethernet insertion: push a connector into a recessed port, past a spring-loaded latch.

Difficulty (paper Sec. V-A): position *and* angle alignment (0.5 mm clearance per side, a
rectangular section so yaw matters), then a firm, decisive push: a spring latch (a capsule on
a preloaded slide joint) protrudes into the port and only yields to a push force of several
newtons. Since the hand's push force is bounded by the commanded step (base.py), a hesitant
operator stalls on the latch and has to push again; friction on a tilted plug catches on the
housing.
"""

from __future__ import annotations

import numpy as np

from rlt.envs import scene
from rlt.envs.base import BimanualEnv, Graspable
from rlt.envs.fixtures import recessed_hole_geoms
from rlt.envs.geometry import euler_to_quat, quat_mul, quat_rotate
from rlt.envs.teleop import ArmCommand, Teleoperator

# Connector section (half sizes) and port clearance.
PLUG_HX, PLUG_HY, PLUG_HZ = 0.006, 0.004, 0.012
CLEARANCE = 0.0005
PORT_TOP = 0.05  # port opening height above the table
PORT_DEPTH = 0.020
FILLET = 0.001
LATCH_DEPTH = 0.007  # latch axis below the port top
LATCH_R = 0.0015
LATCH_PROTRUSION = 0.0009
SEATED_DEPTH = 0.014  # plug tip this far below the port top = inserted (past the latch)
PORT_CENTER = np.array([0.12, 0.10])
# The plug is held with its top 5 mm inside the fingers: tip 7.4 cm below the hand origin.
PLUG_IN_HAND = np.array([0.0, 0.0, -0.05 - PLUG_HZ + 0.005])
STAND_TOP = 0.03  # full-task: the plug stands on a small block, so it can be grasped from above


class EthernetEnv(BimanualEnv):
    task_name = "ethernet"
    instruction = "insert the ethernet cable into the port"
    graspables = (Graspable("plug", "right"),)

    def task_xml(self) -> scene.TaskXml:
        hole = recessed_hole_geoms("port", PLUG_HX + CLEARANCE, PLUG_HY + CLEARANCE, PORT_DEPTH, 0.008, FILLET,
                                   top=PORT_TOP, rgba="0.9 0.88 0.8 1")
        latch_y = PLUG_HY + CLEARANCE + LATCH_R - LATCH_PROTRUSION
        wx = PLUG_HX + CLEARANCE + 0.008
        worldbody = f"""
    <body name="port" pos="{PORT_CENTER[0]} {PORT_CENTER[1]} 0">
      <geom name="port_base" type="box" class="fixture" rgba="0.3 0.3 0.35 1"
            pos="0 0 {(PORT_TOP - PORT_DEPTH - 0.004) / 2}" size="{wx + 0.01} {wx} {(PORT_TOP - PORT_DEPTH - 0.004) / 2}"/>
      {hole}
      <site name="port_mouth" pos="0 0 {PORT_TOP}" size="0.002" rgba="0 1 0 0.5" group="3"/>
      <body name="latch" pos="0 {latch_y} {PORT_TOP - LATCH_DEPTH}">
        <!-- Stiff enough that only a decisive push passes: with the hand drive measured at ~120 N/mm
             of lead, commanded steps <= 0.5 of max stall on it and >= 0.8 pass (seed 3, no noise).
             The armature keeps the stiff spring stable at the 2 ms timestep. -->
        <joint name="latch" type="slide" axis="0 1 0" range="0 0.002" stiffness="45000" springref="-0.002" damping="20" armature="0.5" solreflimit="0.004 1"/>
        <geom name="latch" type="capsule" class="fixture" fromto="{-PLUG_HX} 0 0 {PLUG_HX} 0 0" size="{LATCH_R}" rgba="0.9 0.6 0.1 1" mass="0.005"/>
      </body>
    </body>
    <body name="stand" pos="-0.02 -0.08 0">
      <geom name="stand" type="box" class="fixture" pos="0 0 {STAND_TOP / 2}" size="0.012 0.012 {STAND_TOP / 2}" rgba="0.4 0.5 0.4 1"/>
    </body>
    <body name="plug" pos="-0.02 -0.08 {STAND_TOP + PLUG_HZ}">
      <freejoint name="plug_free"/>
      <geom name="plug" type="box" class="object" size="{PLUG_HX} {PLUG_HY} {PLUG_HZ}" rgba="0.1 0.45 0.85 1" mass="0.02"/>
      <geom name="plug_clip" type="box" class="object" pos="0 {-PLUG_HY - 0.0008} 0.004" size="0.003 0.0008 0.006" rgba="0.1 0.3 0.7 1" mass="0.001" contype="0" conaffinity="0"/>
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
        if setting == "critical":
            # Just before insertion: plug held above the port, a few mm and degrees off.
            yaw = self.port_yaw + rng.uniform(-0.15, 0.15)
            tilt = rng.uniform(-0.05, 0.05, 2)
            q = euler_to_quat(tilt[0], tilt[1], yaw)
            tip_target = np.array([*self.port_xy + rng.uniform(-0.006, 0.006, 2), PORT_TOP + rng.uniform(0.015, 0.03)])
            hand_pos = tip_target - quat_rotate(q, PLUG_IN_HAND + np.array([0, 0, -PLUG_HZ]))
            self.set_hand_pose("right", hand_pos, q)
            in_hand = PLUG_IN_HAND + np.array([rng.uniform(-0.002, 0.002), rng.uniform(-0.001, 0.001), 0])
            self.place_in_hand("plug", in_hand)
            self.was_grasped = True
        else:
            stand_xy = np.array([-0.02, -0.08]) + rng.uniform(-0.02, 0.02, 2)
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

    def is_success(self) -> bool:
        p = self.plug_tip_in_port()
        return bool(p[2] < -SEATED_DEPTH and abs(p[0]) < PLUG_HX and abs(p[1]) < PLUG_HY)

    def in_critical_phase(self) -> bool:
        p = self.plug_tip_in_port()
        return bool(self.is_grasped("plug") and np.hypot(p[0], p[1]) < 0.02 and p[2] < 0.035)

    def is_failure(self) -> bool:
        if self.is_grasped("plug"):
            self.was_grasped = True
        dropped = self.was_grasped and not self.is_grasped("plug") and not self.is_success()
        return bool(super().is_failure() or dropped or self.site_pos("plug_tip")[2] < -0.01)

    def task_state(self) -> dict[str, float]:
        p = self.plug_tip_in_port()
        return {"tip_x": float(p[0]), "tip_y": float(p[1]), "tip_depth": float(-p[2]),
                "latch": float(self.data.qpos[self.model.jnt_qposadr[self.model.joint("latch").id]])}


class EthernetTeleop(Teleoperator):
    """Grasp, carry above the port, align yaw, descend slowly, then push past the latch."""

    def task_reset(self) -> None:
        self.stall = 0
        self.pushing = 0

    def _hand_pose_for_tip(self, env: EthernetEnv, tip_xyz) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose putting the plug tip at `tip_xyz`, the plug aligned with the port."""
        q = euler_to_quat(0, 0, env.port_yaw)
        plug_center = np.asarray(tip_xyz) + quat_rotate(q, np.array([0, 0, PLUG_HZ]))
        return env.hand_pose_for_object("plug", plug_center, q)

    def contact_reached(self, env: EthernetEnv) -> bool:
        return bool(env.plug_tip_in_port()[2] < 0.003)

    def arm_commands(self, env: EthernetEnv) -> dict[str, ArmCommand]:
        left = ArmCommand(pos=np.array(scene.HOME_POS["left"]), quat=np.array([1.0, 0, 0, 0]))
        mouth = np.array([*env.port_xy, PORT_TOP])
        if not env.is_grasped("plug"):
            grasp = env.site_pos("plug_grasp")
            hand_q = env.body_quat("plug")
            hand_target = grasp + np.array([0, 0, 0.05])
            pos, _ = env.hand_pose("right")
            close = np.linalg.norm(env.site_pos("right_grasp") - grasp) < 0.006
            above = np.linalg.norm((pos - hand_target)[:2]) < 0.004
            target = hand_target if above else hand_target + np.array([0, 0, 0.04])
            return {"left": left, "right": ArmCommand(pos=target, quat=hand_q, grip=1.0 if close else -1.0)}
        p = env.plug_tip_in_port()
        lateral = np.hypot(p[0], p[1])
        if p[2] > 0.004 or lateral > 0.0015:
            # Align above the mouth, then descend; realign (back off) if off-centre near contact.
            hover = 0.02 if lateral > 0.004 else 0.002
            pos, q = self._hand_pose_for_tip(env, mouth + np.array([0, 0, hover]))
            near = p[2] < 0.03
            return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=near)}
        # Inside the mouth: push down. A human pushes gently, stalls on the latch, then pushes hard.
        pos, q = self._hand_pose_for_tip(env, mouth + np.array([0, 0, -SEATED_DEPTH - 0.004]))
        moving = np.linalg.norm(env.data.qvel[env.model.jnt_dofadr[env.model.joint("plug_free").id]:][:3]) > 0.004
        self.stall = 0 if moving else self.stall + 1
        if self.stall > 15 and self.pushing == 0:
            self.pushing = 25
        speed = None
        if self.pushing > 0:
            self.pushing -= 1
            speed = 0.9
        return {"left": left, "right": ArmCommand(pos=pos, quat=q, grip=1.0, contact=True, speed=speed)}
