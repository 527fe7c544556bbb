"""The shared bimanual scene: a table, two compliant parallel-jaw hands and three cameras.

Each task adds its own bodies to this scene (`build_scene_xml`). Each hand is a free body
(gravity-compensated, 0.6 kg) driven like an arm under Cartesian impedance control: every
physics substep `BimanualEnv._impedance` applies a spring-damper wrench toward a world-frame
target that the action's delta moves. Measured (MuJoCo 4.0.1, 2026-12-18):
- stiffness 6 N/mm and 20 N m/rad, critically damped; in free space at |a| = 1 the hand moves
  at 0.2 m/s with 0.4 mm of lag (velocity feed-forward), and settles to < 1e-8 m at rest;
- the target leads the measured pose by at most 5 mm / 0.1 rad, so a blocked push saturates
  at ~30 N however long or hard it is commanded (31.2 N measured axially on the screw), and
  the wrench is norm-capped at 40 N / 2 N m (impacts at speed peak above the static push:
  a full-speed plunge onto the Ethernet rim read 33-37 N low-passed);
- the jaws travel their stroke in 0.3 s; a part is released ~0.2 s after the jaws start
  opening, not on the first "open" step.
Hands never collide themselves (contype 0): a grasp is a weld formed when closing jaws reach
a part, so contact forces act on the held parts, where damage limits read them.
"""

from __future__ import annotations

from dataclasses import dataclass

# Physics: 2 ms steps, 10 substeps per 50 Hz control step.
TIMESTEP = 0.002
CONTROL_HZ = 50
N_SUBSTEPS = int(round(1.0 / (CONTROL_HZ * TIMESTEP)))

TABLE_HEIGHT = 0.0  # the table top is the z=0 plane
HAND_SIDES = ("left", "right")

# Where each hand starts in the full-task reset ("home").
HOME_POS = {"left": (-0.18, 0.0, 0.25), "right": (0.18, 0.0, 0.25)}

# Finger travel (m, per finger) from closed (0) to open.
FINGER_OPEN = 0.025
FINGER_PAD_HY = 0.01  # half-width of a finger pad across the fingers (m)
# Jaw travel: full stroke in GRIP_TRAVEL_S. A closing hand takes hold at GRIP_HOLD closure and
# lets go below GRIP_RELEASE, so a drop takes ~0.2 s of opening, as with a real gripper.
GRIP_TRAVEL_S = 0.3
GRIP_HOLD, GRIP_RELEASE = 0.6, 0.3

# The hand drive: an impedance controller (Cartesian spring-damper on each free hand body,
# applied every substep by BimanualEnv._impedance) toward a world-frame target that the
# action's delta moves. The target leads the measured pose by at most LEAD_POS / LEAD_ROT
# (a target further ahead tunnels through thin walls and stores a push that nothing limits);
# the wrench is norm-capped, so a blocked push saturates at F_CAP however long or hard it is
# commanded, like an arm under impedance control. Gains: critically damped for the 0.6 kg hand.
K_POS = 6000.0  # N/m (6 N/mm)
D_POS = 120.0  # N s/m
F_CAP = 40.0  # N
K_ROT = 20.0  # N m/rad
D_ROT = 0.4  # N m s/rad
T_CAP = 2.0  # N m
LEAD_POS = 0.005  # m
LEAD_ROT = 0.1  # rad
# The force on a part is low-passed with this time constant before damage limits apply, so a
# limit reads a force the part feels rather than one substep's constraint impulse.
FORCE_FILTER_S = 0.01

# Contact parameters for precision fits (DESIGN.md, measured with MuJoCo 4.0.1):
# stiff solref ~2x timestep, hard solimp, zero margin. Used by the "precise" default class.
PRECISE_SOLREF = "0.004 1"
PRECISE_SOLIMP = "0.95 0.99 0.0005"

# Contact bits: static fixtures and graspable objects collide with each other;
# hands never collide (their grasp is a weld, see BimanualEnv).
FIXTURE_BITS = 1
OBJECT_BITS = 2


@dataclass(frozen=True)
class TaskXml:
    """MJCF fragments a task adds to the shared scene."""

    worldbody: str = ""
    equality: str = ""
    contact: str = ""
    asset: str = ""
    default: str = ""
    sensor: str = ""


# The wrist camera, in the hand's frame: 4.5 cm off along -y, 2 cm below the palm, looking 33 deg
# from vertical towards +y. One place, so a benchmark can try another (benchmarks/grasp_visibility.py).
WRIST_CAMERA = {"pos": "0 -0.045 -0.02", "xyaxes": "1 0 0 0 0.84 0.54", "fovy": 75}


def _hand_xml(side: str) -> str:
    x, y, z = HOME_POS[side]
    cam = WRIST_CAMERA
    # The hand's -z axis points from the palm to the fingertips; the grasp site sits
    # between the fingertips. The wrist camera looks down the gripper, tilted inward.
    return f"""
    <body name="{side}_hand" pos="{x} {y} {z}" gravcomp="1">
      <freejoint name="{side}_hand_free"/>
      <inertial pos="0 0 0" mass="0.6" diaginertia="0.002 0.002 0.002"/>
      <geom name="{side}_palm" type="box" size="0.035 0.012 0.012" class="hand"/>
      <geom name="{side}_wrist_link" type="cylinder" size="0.015 0.03" pos="0 0 0.04" class="hand"/>
      <site name="{side}_grasp" pos="0 0 -0.05" size="0.004" rgba="1 0 0 0.3" group="3"/>
      <camera name="{side}_wrist" pos="{cam['pos']}" xyaxes="{cam['xyaxes']}" fovy="{cam['fovy']}"/>
      <body name="{side}_finger_a" pos="0.004 0 -0.03" gravcomp="1">
        <joint name="{side}_finger_a" type="slide" axis="1 0 0" range="0 {FINGER_OPEN}" damping="5" armature="0.01"/>
        <geom type="box" size="0.004 {FINGER_PAD_HY} 0.022" class="hand" rgba="0.25 0.25 0.3 1"/>
      </body>
      <body name="{side}_finger_b" pos="-0.004 0 -0.03" gravcomp="1">
        <joint name="{side}_finger_b" type="slide" axis="-1 0 0" range="0 {FINGER_OPEN}" damping="5" armature="0.01"/>
        <geom type="box" size="0.004 {FINGER_PAD_HY} 0.022" class="hand" rgba="0.25 0.25 0.3 1"/>
      </body>
    </body>
    <body name="{side}_target" mocap="true" pos="{x} {y} {z}">
      <geom type="sphere" size="0.003" contype="0" conaffinity="0" rgba="0 1 0 0.2" group="3"/>
    </body>"""


def build_scene_xml(task: TaskXml, image_size: int = 64, name: str = "rlt") -> str:
    """Return the full MJCF of the bimanual scene with the task's fragments merged in.

    The offscreen buffer is sized to the camera image and shadows/multisampling are off:
    three 64x64 frames then render in ~1 ms on llvmpipe instead of ~100 ms.
    """
    hands = "".join(_hand_xml(s) for s in HAND_SIDES)
    welds = ""  # the hands are driven by the impedance wrench, not welded to their targets
    actuators = "".join(
        f'<position name="{s}_finger_{f}" joint="{s}_finger_{f}" kp="300" ctrlrange="0 {FINGER_OPEN}"/>'
        for s in HAND_SIDES
        for f in ("a", "b")
    )
    return f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" cone="pyramidal" integrator="implicitfast" noslip_iterations="0"/>
  <visual>
    <global offwidth="{image_size}" offheight="{image_size}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64" rgb1="0.55 0.5 0.45" rgb2="0.5 0.45 0.4"/>
    <material name="table" texture="grid" texrepeat="8 8"/>
    {task.asset}
  </asset>
  <default>
    <default class="hand">
      <geom contype="0" conaffinity="0" rgba="0.35 0.35 0.4 1"/>
    </default>
    <default class="precise">
      <geom solref="{PRECISE_SOLREF}" solimp="{PRECISE_SOLIMP}" margin="0" friction="0.6 0.005 0.0001"/>
    </default>
    <default class="fixture">
      <geom contype="{FIXTURE_BITS}" conaffinity="{OBJECT_BITS}" solref="{PRECISE_SOLREF}" solimp="{PRECISE_SOLIMP}" margin="0" friction="0.6 0.005 0.0001"/>
    </default>
    <default class="object">
      <geom contype="{OBJECT_BITS}" conaffinity="{FIXTURE_BITS | OBJECT_BITS}" solref="{PRECISE_SOLREF}" solimp="{PRECISE_SOLIMP}" margin="0" friction="0.6 0.005 0.0001"/>
    </default>
    {task.default}
  </default>
  <worldbody>
    <light pos="0 -0.3 1.2" dir="0 0.2 -1" castshadow="false"/>
    <geom name="table" type="box" size="0.6 0.4 0.02" pos="0 0 -0.02" material="table" class="fixture"/>
    <camera name="base" pos="0 -0.38 0.36" xyaxes="1 0 0 0 0.62 0.78" fovy="50"/>
    {hands}
    {task.worldbody}
  </worldbody>
  <equality>
    {welds}
    {task.equality}
  </equality>
  <contact>
    {task.contact}
  </contact>
  <actuator>
    {actuators}
  </actuator>
  <sensor>
    {task.sensor}
  </sensor>
</mujoco>"""
