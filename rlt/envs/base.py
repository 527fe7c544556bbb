"""`BimanualEnv`: the Gymnasium environment every task subclasses.

Action (14-D, per step at 50 Hz), for each arm in the order left, right:
    [dx, dy, dz, rx, ry, rz, grip] in [-1, 1]
    - dx..dz: end-effector translation, scaled by `max_dpos` metres per step,
    - rx..rz: end-effector rotation (world-frame axis-angle), scaled by `max_drot` rad/step,
    - grip:   > 0 closes the gripper (grasps an object between the fingers), <= 0 opens it.
Actions outside [-1, 1] are clipped; NaN or inf raise `ValueError` naming the offending entries.

The delta is applied to the *measured* hand pose (the mocap target never leads the hand by
more than one step's delta), so the push force on a fixture is bounded and proportional to
the commanded step. Observation: three RGB cameras (`base`, `left_wrist`, `right_wrist`) and
a 28-D proprio vector (per arm: position 3, quaternion 4, gripper opening 1, linear velocity 3,
angular velocity 3).

Each episode runs in one of two settings (Sec. V-A of the paper):
    "critical": reset to just before the critical phase, slightly randomized;
    "full":     reset from the home pose; the policy must grasp and transport first.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from rlt.envs import scene  # noqa: E402
from rlt.envs.geometry import (  # noqa: E402
    axis_angle_to_quat,
    quat_conj,
    quat_mul,
    quat_rotate,
    rotation_error,
    twist_about,
)

ACTION_DIM = 14
ARM_ACTION_DIM = 7
PROPRIO_DIM = 28
CLOSING_AXIS = np.array([1.0, 0.0, 0.0])  # the fingers slide along the hand's x (scene._hand_xml)
CAMERAS = ("base", "left_wrist", "right_wrist")
SETTINGS = ("critical", "full")
PHASES = ("approach", "grasp", "transport", "critical")  # BimanualEnv.phase, in task order


@dataclass(frozen=True)
class EnvConfig:
    """Knobs shared by all tasks."""

    image_size: int = 64  # square RGB images from each camera
    render: bool = True  # False: observations carry no images (teleop statistics, tests)
    max_dpos: float = 0.004  # metres per control step at |a| = 1 (0.2 m/s)
    max_drot: float = 0.04  # radians per control step at |a| = 1 (2 rad/s)
    critical_time_limit: float = 12.0  # seconds, critical-phase setting
    full_time_limit: float = 30.0  # seconds, full-task setting
    # False: a true success does not end the episode (failures and time limits still do; info
    # still says "success"), so that a learned reward alone ends it (train_online.reward: learned)
    terminate_on_success: bool = True

    def __post_init__(self):
        if self.image_size < 16 or self.image_size > 512:
            raise ValueError(f"image_size must be in [16, 512], got {self.image_size}")
        for k in ("max_dpos", "max_drot", "critical_time_limit", "full_time_limit"):
            if getattr(self, k) <= 0:
                raise ValueError(f"{k} must be > 0, got {getattr(self, k)}")


@dataclass(frozen=True)
class Graspable:
    """An object a hand may grasp: its body, the hand's grasp weld, and a capture radius."""

    body: str
    side: str
    radius: float = 0.008  # grasp site within this distance of the object's grasp site when the jaws close
    # A flat-sided part (a connector's body) is squared by the closing jaws: their pads turn it
    # until its sides lie flat on them and centre it between them. It keeps only its turn about
    # the closing axis (it may pivot between the pads) and its offset across and along the
    # fingers. Misaligned by more than `square_within` (rad), the jaws close on its corners and
    # it slips out: no grasp. Without this the weld would hold the part at whatever angle the
    # jaws met it, a pose no pair of flat pads can hold (docs/findings.md, 2026-12-22).
    squares: bool = False
    square_within: float = math.radians(40.0)


class BimanualEnv(gym.Env):
    """Base class: scene, control, cameras, grasp welds. Tasks fill in the abstract hooks."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": scene.CONTROL_HZ}

    # --- task hooks -------------------------------------------------------------------
    task_name: str = "base"
    instruction: str = ""
    graspables: tuple[Graspable, ...] = ()

    def task_xml(self) -> scene.TaskXml:
        raise NotImplementedError

    def _reset_task(self, setting: str, rng: np.random.Generator) -> None:
        """Place objects/hands for `setting`; called after mj_resetData."""
        raise NotImplementedError

    def is_success(self) -> bool:
        raise NotImplementedError

    def in_critical_phase(self) -> bool:
        """True once the state is where an operator would hand control to RL."""
        raise NotImplementedError

    # Bodies whose summed contact force is "the force on the part" (damage limits apply to it).
    force_bodies: tuple[str, ...] = ()

    def damage_check(self) -> str | None:
        """Called after every control step: a damage reason (e.g. "bent_pins") if the force on the
        part (`part_force_peak`, N) broke it. Damage ends the episode as a failure."""
        return None

    def task_failure(self) -> str | None:
        """A task's unrecoverable states (dropped part, stripped screw, ...): a reason or None."""
        return None

    def failure_reason(self) -> str | None:
        """Why the episode has failed (None while it has not): damage, a task rule, or a hand under
        the table. Every failure has a name, counted in the per-episode rows."""
        if self.damage is not None:
            return self.damage
        if np.any(self.data.xpos[self._hand_ids, 2] < scene.TABLE_HEIGHT - 0.005):
            return "hand_under_table"
        return self.task_failure()

    def is_failure(self) -> bool:
        """An unrecoverable state (damaged or dropped part, hand under the table, ...)."""
        return self.failure_reason() is not None

    def task_state(self) -> dict[str, float]:
        """Privileged scalars for the teleoperator and for logging."""
        return {}

    def phase(self) -> str:
        """Where the episode is, in the order of PHASES: "critical" once the critical-phase
        detector has fired, "transport" while a part is held, "grasp" while an open hand is
        within 5 cm of a part, else "approach". Evaluation reports where episodes end."""
        if self.critical_latched:
            return "critical"
        if any(self.is_grasped(g.body) for g in self.graspables):
            return "transport"
        if any(self._grasp_distance(g) < 0.05 for g in self.graspables):
            return "grasp"
        return "approach"

    # --- construction -------------------------------------------------------------------
    def __init__(self, setting: str = "critical", config: EnvConfig | None = None, render_mode: str | None = None,
                 **overrides):
        if setting not in SETTINGS:
            raise ValueError(f"setting must be one of {SETTINGS}, got {setting!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self._viewer = None
        self.config = config or EnvConfig(**overrides)
        self.setting = setting
        self.model = mujoco.MjModel.from_xml_string(
            scene.build_scene_xml(self.task_xml(), self.config.image_size, self.task_name)
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._hand_ids = np.array([m.body(f"{s}_hand").id for s in scene.HAND_SIDES])
        self._target_mocap = np.array([m.body_mocapid[m.body(f"{s}_target").id] for s in scene.HAND_SIDES])
        self._grasp_site = np.array([m.site(f"{s}_grasp").id for s in scene.HAND_SIDES])
        self._finger_act = np.array(
            [[m.actuator(f"{s}_finger_{f}").id for f in "ab"] for s in scene.HAND_SIDES]
        )
        self._finger_qpos = np.array(
            [[m.jnt_qposadr[m.joint(f"{s}_finger_{f}").id] for f in "ab"] for s in scene.HAND_SIDES]
        )
        self._hand_dof = np.array([m.jnt_dofadr[m.joint(f"{s}_hand_free").id] for s in scene.HAND_SIDES])
        self._grasp_eq = {}
        for g in self.graspables:
            self._grasp_eq[g.body] = m.equality(f"{g.body}_grasp").id
        # Geoms whose contact force counts as force on the part (damage, the force in `info`).
        self._part_geom = np.zeros(m.ngeom, dtype=bool)
        for body in self.force_bodies:
            bid = m.body(body).id
            self._part_geom[m.geom_bodyid == bid] = True
        n = len(scene.HAND_SIDES)
        self._target_pos, self._target_quat = np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1))
        self._prev_target_pos, self._prev_target_quat = self._target_pos.copy(), self._target_quat.copy()
        self._target_vel, self._target_rotvel = np.zeros((n, 3)), np.zeros((n, 3))
        d = self.data  # views into MjData's buffers (they live as long as `data`): cheap per substep
        self._hand_views = [(d.xpos[h], d.xquat[h], d.qvel[dof : dof + 6], d.xfrc_applied[h])
                            for h, dof in zip(self._hand_ids, self._hand_dof)]
        self._grip = np.zeros(n)  # jaw closure per hand, 0 open .. 1 closed; travels at a finite rate
        self.part_force = 0.0  # low-passed contact force on the part (N)
        self.part_force_peak = 0.0  # its peak over the last control step
        self.damage: str | None = None
        self._renderer = None
        self._scratch = None  # MjData for what-if checks (pull_out_holds)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        spaces = {"proprio": gym.spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32)}
        if self.config.render:
            n = self.config.image_size
            for cam in CAMERAS:
                spaces[cam] = gym.spaces.Box(0, 255, (n, n, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.np_random_task = np.random.default_rng(0)
        self.step_count = 0
        self.critical_latched = False

    # --- gym API --------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return 1.0 / scene.CONTROL_HZ

    @property
    def time_limit_steps(self) -> int:
        limit = self.config.critical_time_limit if self.setting == "critical" else self.config.full_time_limit
        return int(round(limit * scene.CONTROL_HZ))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        setting = options.get("setting", self.setting)
        if setting not in SETTINGS:
            raise ValueError(f"options['setting'] must be one of {SETTINGS}, got {setting!r}")
        self.setting = setting
        # The task's own RNG is its only randomness (same seed -> same episode).
        self.np_random_task = np.random.default_rng(seed if seed is not None else self.np_random.integers(2**31))
        mujoco.mj_resetData(self.model, self.data)
        for eq in self._grasp_eq.values():
            self.data.eq_active[eq] = 0
        self._grip[:] = 0.0
        self.part_force = self.part_force_peak = 0.0
        self.damage = None
        self._reset_task(setting, self.np_random_task)
        mujoco.mj_forward(self.model, self.data)
        self._sync_targets_to_hands()
        self.step_count = 0
        self.critical_latched = self.in_critical_phase()
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(self, action):
        action = self._check_action(action)
        self._apply_action(action)
        peak = 0.0
        decay = scene.TIMESTEP / scene.FORCE_FILTER_S
        for k in range(scene.N_SUBSTEPS):
            self._impedance((k + 1) / scene.N_SUBSTEPS)
            mujoco.mj_step(self.model, self.data)
            self.part_force += decay * (self._contact_force_on_part() - self.part_force)
            peak = max(peak, self.part_force)
        self.part_force_peak = peak
        self.step_count += 1
        if self.damage is None:
            self.damage = self.damage_check()
        if not self.critical_latched and self.in_critical_phase():
            self.critical_latched = True
        success = self.is_success()
        failure = (not success) and self.is_failure()
        if not np.all(np.isfinite(self.data.qpos)):
            raise FloatingPointError(f"{self.task_name}: simulation state became non-finite at step {self.step_count}")
        terminated = failure or (success and self.config.terminate_on_success)
        truncated = not terminated and self.step_count >= self.time_limit_steps
        reward = 1.0 if success else 0.0
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, self._info(success, failure)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # --- control --------------------------------------------------------------------------
    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            raise ValueError(f"action has non-finite entries at indices {np.flatnonzero(bad).tolist()}: {a[bad]}")
        return np.clip(a, -1.0, 1.0)

    def _apply_action(self, a: np.ndarray) -> None:
        """Move each hand's world-frame target by the commanded delta, bounded to lead the measured
        pose by at most `scene.LEAD_POS` / `scene.LEAD_ROT`; set the grippers' travel direction."""
        self._prev_target_pos = self._target_pos.copy()
        self._prev_target_quat = self._target_quat.copy()
        for i, side in enumerate(scene.HAND_SIDES):
            arm = a[i * ARM_ACTION_DIM : (i + 1) * ARM_ACTION_DIM]
            hid = self._hand_ids[i]
            pos, quat = self.data.xpos[hid], self.data.xquat[hid]
            target = self._target_pos[i] + arm[:3] * self.config.max_dpos
            lead = target - pos
            n = np.linalg.norm(lead)
            if n > scene.LEAD_POS:
                target = pos + lead * (scene.LEAD_POS / n)
            tq = quat_mul(axis_angle_to_quat(arm[3:6] * self.config.max_drot), self._target_quat[i])
            rlead = rotation_error(quat, tq)
            n = np.linalg.norm(rlead)
            if n > scene.LEAD_ROT:
                tq = quat_mul(axis_angle_to_quat(rlead * (scene.LEAD_ROT / n)), quat)
            self._target_pos[i] = target
            self._target_quat[i] = tq / np.linalg.norm(tq)
            self.data.mocap_pos[self._target_mocap[i]] = target  # a marker only (group 3): nothing pulls on it
            self.data.mocap_quat[self._target_mocap[i]] = self._target_quat[i]
            closing = arm[6] > 0.0
            step = 1.0 / (scene.GRIP_TRAVEL_S * scene.CONTROL_HZ)
            self._grip[i] = min(1.0, self._grip[i] + step) if closing else max(0.0, self._grip[i] - step)
            self._update_grasp(side, i, closing)
            held = self._finger_closed_width(side)
            self.data.ctrl[self._finger_act[i]] = max(held, scene.FINGER_OPEN * (1.0 - self._grip[i]))
        # Within the control step the targets sweep from the previous to the new pose; their
        # velocity is the impedance law's feed-forward, so free motion tracks without lag.
        self._target_vel = (self._target_pos - self._prev_target_pos) * scene.CONTROL_HZ
        self._target_rotvel = np.stack(
            [rotation_error(self._prev_target_quat[i], self._target_quat[i]) for i in range(len(scene.HAND_SIDES))]
        ) * scene.CONTROL_HZ

    def _impedance(self, alpha: float) -> None:
        """Spring-damper wrench on each hand toward its target, norm-capped like an arm under
        impedance control: F = K (x* - x) + D (v* - v), |F| <= F_CAP; the same for the torque.
        The position target sweeps from the previous to the new one within the control step
        (`alpha` in (0, 1]); the orientation target steps (<= max_drot, the damping smooths it).
        It runs every substep: plain float arithmetic on views of MjData cached at construction is
        several times cheaper here than NumPy on 3-vectors."""
        K, D, Kr, Dr = scene.K_POS, scene.D_POS, scene.K_ROT, scene.D_ROT
        for i, (xpos, xquat, qvel, xfrc) in enumerate(self._hand_views):
            p0, p1, v_t = self._prev_target_pos[i].tolist(), self._target_pos[i].tolist(), self._target_vel[i].tolist()
            x, v = xpos.tolist(), qvel.tolist()
            f = [K * (p0[k] + alpha * (p1[k] - p0[k]) - x[k]) + D * (v_t[k] - v[k]) for k in range(3)]
            # Rotation error: the rotation vector of q* conj(q) (world frame, shortest way round).
            qw, qx, qy, qz = xquat.tolist()
            tw, tx, ty, tz = self._target_quat[i].tolist()
            ew = tw * qw + tx * qx + ty * qy + tz * qz
            ex, ey, ez = qw * tx - tw * qx - (ty * qz - tz * qy), qw * ty - tw * qy - (tz * qx - tx * qz), \
                qw * tz - tw * qz - (tx * qy - ty * qx)
            if ew < 0.0:
                ew, ex, ey, ez = -ew, -ex, -ey, -ez
            sn = math.sqrt(ex * ex + ey * ey + ez * ez)
            g = 2.0 * math.atan2(sn, ew) / sn if sn > 1e-12 else 2.0
            # Free joint: the angular velocity is in the body frame; rotate it by q into the world.
            wx, wy, wz = v[3], v[4], v[5]
            cx, cy, cz = qy * wz - qz * wy, qz * wx - qx * wz, qx * wy - qy * wx
            wx, wy, wz = (wx + 2 * (qw * cx + qy * cz - qz * cy), wy + 2 * (qw * cy + qz * cx - qx * cz),
                          wz + 2 * (qw * cz + qx * cy - qy * cx))
            r_t = self._target_rotvel[i].tolist()
            t = [Kr * g * ex + Dr * (r_t[0] - wx), Kr * g * ey + Dr * (r_t[1] - wy), Kr * g * ez + Dr * (r_t[2] - wz)]
            nf, nt = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2), math.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2)
            cf = scene.F_CAP / nf if nf > scene.F_CAP else 1.0
            ct = scene.T_CAP / nt if nt > scene.T_CAP else 1.0
            xfrc[:] = (f[0] * cf, f[1] * cf, f[2] * cf, t[0] * ct, t[1] * ct, t[2] * ct)

    def _finger_closed_width(self, side: str) -> float:
        """Finger opening when closed: the held object's half-width, else fully shut."""
        for g in self.graspables:
            if g.side == side and self.data.eq_active[self._grasp_eq[g.body]]:
                return self.grasp_width(g.body)
        return 0.0

    def grasp_width(self, body: str) -> float:
        """Per-finger opening when holding `body` (visual only: fingers do not collide)."""
        return 0.006

    def _update_grasp(self, side: str, i: int, closing: bool) -> None:
        """The jaws take hold when, closing, they reach `GRIP_HOLD` with the object between them
        (already-closed jaws swept onto an object do not grasp it), and let go once opened below
        `GRIP_RELEASE`: a drop takes a few steps of opening, not one."""
        step = 1.0 / (scene.GRIP_TRAVEL_S * scene.CONTROL_HZ)
        crossed = closing and self._grip[i] - step < scene.GRIP_HOLD <= self._grip[i]
        for g in self.graspables:
            if g.side != side:
                continue
            eq = self._grasp_eq[g.body]
            if crossed and not self.data.eq_active[eq]:
                if self._grasp_distance(g) < g.radius:
                    self._take_hold(g)
            elif self._grip[i] < scene.GRIP_RELEASE and self.data.eq_active[eq]:
                self.data.eq_active[eq] = 0

    def _contact_force_on_part(self) -> float:
        """Summed normal force (N) of the contacts on `force_bodies` in the current substep."""
        d = self.data
        nc = d.ncon
        if nc == 0 or not self.force_bodies:
            return 0.0
        c = d.contact
        hit = self._part_geom[c.geom1[:nc]] | self._part_geom[c.geom2[:nc]]
        total = 0.0
        for j in np.flatnonzero(hit):
            adr, dim = c.efc_address[j], c.dim[j]
            if adr < 0:
                continue
            # Pyramidal cone: the normal force is the sum of the 2 (dim - 1) edge forces.
            total += d.efc_force[adr : adr + (1 if dim == 1 else 2 * (dim - 1))].sum()
        return float(total)

    def _grasp_distance(self, g: Graspable) -> float:
        site = self.data.site_xpos[self._grasp_site[scene.HAND_SIDES.index(g.side)]]
        obj_site = self.data.site_xpos[self.model.site(f"{g.body}_grasp").id]
        return float(np.linalg.norm(site - obj_site))

    def attach(self, body: str, rel_pos=None, rel_quat=None) -> None:
        """Weld `body` to its hand at the current relative pose (or a given one).

        The weld holds body2 (the object) at `rel_pos`, `rel_quat` in body1's (the hand's) frame.
        """
        eq = self._grasp_eq[body]
        if rel_pos is None:
            rel_pos, rel_quat = self.relative_pose(body)
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = rel_pos
        self.model.eq_data[eq, 6:10] = rel_quat
        self.model.eq_data[eq, 10] = 1.0
        self.data.eq_active[eq] = 1

    def _side_of(self, body: str) -> int:
        """Index (in scene.HAND_SIDES) of the hand that grasps `body`."""
        return scene.HAND_SIDES.index(next(g.side for g in self.graspables if g.body == body))

    def relative_pose(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """`body`'s pose in its hand's frame now (position, quaternion)."""
        hid = self._hand_ids[self._side_of(body)]
        bid = self.model.body(body).id
        hq_inv = quat_conj(self.data.xquat[hid])
        return quat_rotate(hq_inv, self.data.xpos[bid] - self.data.xpos[hid]), quat_mul(hq_inv, self.data.xquat[bid])

    def _take_hold(self, g: Graspable) -> None:
        """The jaws close on `g` within its capture radius: weld it where it is, or, for a part the
        jaws square (`Graspable.squares`), where the pads put it; the weld pulls it there within
        a few substeps, as the pads would."""
        rel_pos, rel_quat = self.relative_pose(g.body)
        if g.squares:
            rel_quat, misaligned = twist_about(rel_quat, CLOSING_AXIS)
            if misaligned > g.square_within:
                return
            rel_pos = np.array([0.0, rel_pos[1], rel_pos[2]])
        self.attach(g.body, rel_pos, rel_quat)

    def hand_pose_for_object(self, body: str, obj_pos, obj_quat) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose that puts the grasped `body` at (obj_pos, obj_quat), given its actual grip.

        Uses the grasp weld's relative pose, so an object grasped off-centre or rotated in the
        hand is still placed exactly (what a human operator does by looking at the object).
        """
        eq = self._grasp_eq[body]
        rel_pos, rel_quat = self.model.eq_data[eq, 3:6], self.model.eq_data[eq, 6:10]
        hand_quat = quat_mul(np.asarray(obj_quat, dtype=float), quat_conj(rel_quat))
        return np.asarray(obj_pos, dtype=float) - quat_rotate(hand_quat, rel_pos), hand_quat

    def is_grasped(self, body: str) -> bool:
        return bool(self.data.eq_active[self._grasp_eq[body]])

    def _sync_targets_to_hands(self) -> None:
        for i in range(len(scene.HAND_SIDES)):
            self._target_pos[i] = self.data.xpos[self._hand_ids[i]]
            self._target_quat[i] = self.data.xquat[self._hand_ids[i]]
            self.data.mocap_pos[self._target_mocap[i]] = self._target_pos[i]
            self.data.mocap_quat[self._target_mocap[i]] = self._target_quat[i]
        self._prev_target_pos[:] = self._target_pos
        self._prev_target_quat[:] = self._target_quat
        self._target_vel[:] = 0.0
        self._target_rotvel[:] = 0.0

    # --- helpers for tasks ----------------------------------------------------------------
    def set_hand_pose(self, side: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Place a hand (and its mocap target) at a pose; used by resets."""
        jid = self.model.joint(f"{side}_hand_free").id
        adr = self.model.jnt_qposadr[jid]
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = np.asarray(quat) / np.linalg.norm(quat)
        mid = self._target_mocap[scene.HAND_SIDES.index(side)]
        self.data.mocap_pos[mid] = pos
        self.data.mocap_quat[mid] = quat

    def shift_body(self, body: str, offset) -> None:
        """Move a free body by `offset` (world frame, m; its first len(offset) axes) without
        stepping (perception views); call mujoco.mj_forward before reading or rendering."""
        offset = np.asarray(offset, dtype=float)
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.model.body(body).id]]
        self.data.qpos[adr : adr + len(offset)] += offset

    def shift_hand(self, side: str, offset) -> None:
        """`shift_body` for a hand, its drive target moved with it, so nothing pulls it back: a view
        of the hand off its path."""
        self.shift_body(f"{side}_hand", offset)
        self._target_pos[scene.HAND_SIDES.index(side), : len(offset)] += np.asarray(offset, dtype=float)

    def turn_hand(self, side: str, yaw: float) -> None:
        """Turn a hand by `yaw` (rad) about the world's vertical through its origin, its drive
        target with it (a view of the hand turned off the part it is over; `shift_hand`); call
        mujoco.mj_forward before reading or rendering."""
        turn = axis_angle_to_quat(np.array([0.0, 0.0, yaw]))
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.model.body(f"{side}_hand").id]]
        self.data.qpos[adr + 3 : adr + 7] = quat_mul(turn, self.data.qpos[adr + 3 : adr + 7])
        i = scene.HAND_SIDES.index(side)
        self._target_quat[i] = quat_mul(turn, self._target_quat[i])

    def set_free_body_pose(self, body: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        bid = self.model.body(body).id
        jid = self.model.body_jntadr[bid]
        adr = self.model.jnt_qposadr[jid]
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = np.asarray(quat) / np.linalg.norm(quat)

    def place_in_hand(self, body: str, rel_pos, rel_quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Put `body` at a pose relative to its hand and weld it there (critical-phase resets)."""
        side = self._side_of(body)
        hid = self._hand_ids[side]
        mujoco.mj_kinematics(self.model, self.data)
        hpos, hquat = self.data.xpos[hid].copy(), self.data.xquat[hid].copy()
        rel_quat = np.asarray(rel_quat, dtype=float) / np.linalg.norm(rel_quat)
        self.set_free_body_pose(body, hpos + quat_rotate(hquat, rel_pos), quat_mul(hquat, rel_quat))
        self.attach(body, np.asarray(rel_pos, dtype=float), rel_quat)
        self.data.qpos[self._finger_qpos[side]] = self.grasp_width(body)
        self._grip[side] = 1.0

    def pull_out_holds(self, body: str, tip_site: str, force: float, seconds: float, max_rise: float) -> bool:
        """The retention check of a latched part: in a scratch copy of the state, release every
        grasp and stop all motion, let it settle, then pull `body` up with a force ramped to
        `force` N (quasi-static, as a person tugs on a cable) and held, `seconds` in all. True if
        `tip_site` rose by less than `max_rise` m: the latch (or the contacts' grip) holds it."""
        m = self.model
        if self._scratch is None:
            self._scratch = mujoco.MjData(m)
        d = self._scratch
        mujoco.mj_copyData(d, m, self.data)
        for eq in self._grasp_eq.values():
            d.eq_active[eq] = 0
        d.xfrc_applied[:] = 0.0
        d.qvel[:] = 0.0
        bid, sid = m.body(body).id, m.site(tip_site).id
        z0 = d.site_xpos[sid][2]
        n = int(round(seconds / scene.TIMESTEP))
        for k in range(n + n // 2):
            d.xfrc_applied[bid, 2] = force * min(1.0, max(0.0, (k - n // 4) / (n // 2)))
            mujoco.mj_step(m, d)
        return bool(d.site_xpos[sid][2] - z0 < max_rise)

    def target_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Where the drive pulls the hand: the commanded (leader) pose, within the lead bound."""
        i = scene.HAND_SIDES.index(side)
        return self._target_pos[i].copy(), self._target_quat[i].copy()

    def hand_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        hid = self._hand_ids[scene.HAND_SIDES.index(side)]
        return self.data.xpos[hid].copy(), self.data.xquat[hid].copy()

    def site_pos(self, name: str) -> np.ndarray:
        return self.data.site_xpos[self.model.site(name).id].copy()

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.xpos[self.model.body(name).id].copy()

    def body_quat(self, name: str) -> np.ndarray:
        return self.data.xquat[self.model.body(name).id].copy()

    # --- observation ------------------------------------------------------------------------
    def proprio(self) -> np.ndarray:
        out = []
        vel = np.zeros(6)
        for i in range(len(scene.HAND_SIDES)):
            hid = self._hand_ids[i]
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, hid, vel, 0)
            grip = self.data.qpos[self._finger_qpos[i]].mean() / scene.FINGER_OPEN
            out += [self.data.xpos[hid], self.data.xquat[hid], [grip], vel[3:], vel[:3]]
        return np.concatenate(out).astype(np.float32)

    def render_cameras(self) -> dict[str, np.ndarray]:
        if self._renderer is None:
            n = self.config.image_size
            self._renderer = mujoco.Renderer(self.model, n, n)
        frames = {}
        for cam in CAMERAS:
            self._renderer.update_scene(self.data, camera=cam)
            frames[cam] = self._renderer.render().copy()
        return frames

    def render(self):
        """Gymnasium render: "rgb_array" gives the three cameras side by side (H x 3W x 3, uint8);
        "human" opens (once) and refreshes MuJoCo's passive viewer, which needs a display."""
        if self.render_mode == "human":
            if self._viewer is None:
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
            self._viewer.sync()
            return None
        frames = self.render_cameras()
        return np.concatenate([frames[c] for c in CAMERAS], axis=1)

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {"proprio": self.proprio()}
        if self.config.render:
            obs.update(self.render_cameras())
        return obs

    def _info(self, success: bool | None = None, failure: bool | None = None) -> dict[str, Any]:
        return {
            "success": self.is_success() if success is None else success,
            "failure": self.is_failure() if failure is None else failure,
            "failure_reason": self.failure_reason(),
            "phase": self.phase(),
            "part_force": self.part_force_peak,
            "critical_phase": self.critical_latched,
            "setting": self.setting,
            "step": self.step_count,
            "time": self.step_count * self.dt,
            "task_state": self.task_state(),
        }
