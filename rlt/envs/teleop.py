"""The simulated teleoperator: a scripted expert that behaves like a human at the controls.

It reads privileged simulator state (a human sees the scene) and is *reactive*: every step it
decides from the current state what to do, so it can take over from any state mid-episode
(the intervention source of online RL, Sec. IV "Rollout") as well as record demonstrations.

Human-like imperfections, all configurable in `TeleopConfig` and measured per episode:
- noise: white noise plus a slowly drifting bias on the commanded deltas;
- slowness near contact: inside the critical phase it moves at `contact_speed` of its
  free-space speed, and pauses now and then;
- probing: when it reaches the contact point it sometimes retreats a little, readjusts and
  approaches again (`probe_prob`, up to `max_probes` per episode); each retreat is counted.
Task subclasses implement `arm_commands` (what each arm should do now) and use the helpers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rlt.envs.base import ARM_ACTION_DIM, BimanualEnv
from rlt.envs.geometry import rotation_error
from rlt.envs.scene import HAND_SIDES


@dataclass(frozen=True)
class TeleopConfig:
    """How human-like (noisy, slow, hesitant) the scripted operator is."""

    free_speed: float = 0.8  # fraction of the max per-step delta in free space
    contact_speed: float = 0.2  # fraction of the max delta once in the critical phase
    noise_std: float = 0.08  # white noise on normalized actions
    bias_std: float = 0.05  # stationary std of the drifting (OU) bias
    bias_tau: float = 0.5  # seconds: correlation time of the bias
    probe_prob: float = 0.5  # chance of a retreat-and-readjust at each contact approach
    max_probes: int = 3  # retreats per episode at most
    probe_retreat: float = 0.012  # metres backed off on a retreat
    pause_prob: float = 0.02  # per-step chance of a short pause in the critical phase
    pause_steps: int = 10  # steps a pause lasts
    gain: float = 1.0  # proportional gain (per-step fraction of the error closed)
    contact_noise: float = 0.3  # noise scale during contact motions: a person steadies the hand near contact

    def __post_init__(self):
        for k in ("free_speed", "contact_speed", "probe_prob", "pause_prob"):
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"teleop.{k} must be in [0, 1], got {v}")
        for k in ("noise_std", "bias_std", "probe_retreat", "bias_tau", "gain", "contact_noise"):
            if getattr(self, k) < 0:
                raise ValueError(f"teleop.{k} must be >= 0, got {getattr(self, k)}")
        if self.max_probes < 0 or self.pause_steps < 0:
            raise ValueError("teleop.max_probes and teleop.pause_steps must be >= 0")


# m: a touch counts as the contact approach (where the operator may probe) only this close to
# the opening's axis; the parts' stands are 15-25 cm away. On the full task's stand the connectors
# sit lower than their port or socket, so a test on height alone fired right after the grasp: the
# operator "probed" into the stand (the retreat backs off from the lift target, down or sideways,
# for 10-18 steps, up to max_probes times), a stall that nothing in the state announces and that a
# clone of it could not leave (docs/findings.md, 2026-12-21, evening).
CONTACT_RADIUS = 0.03


@dataclass
class ArmCommand:
    """Desired end-effector pose of one arm; the teleoperator turns it into a bounded delta."""

    pos: np.ndarray | None = None  # None: hold position
    quat: np.ndarray | None = None  # None: hold orientation
    grip: float = -1.0  # > 0 closed
    speed: float | None = None  # fraction of the max delta; None: free or contact speed
    contact: bool = False  # True: this motion makes contact (slow, may probe)
    away: np.ndarray | None = None  # where a probe backs off to; None: from the commanded pose to the hand


@dataclass
class TeleopStats:
    retreats: int = 0
    pauses: int = 0
    steps: int = 0
    critical_steps: int = 0
    extra: dict = field(default_factory=dict)


class Teleoperator:
    """Base class. Subclasses implement `arm_commands(env) -> {side: ArmCommand}`."""

    def __init__(self, env: BimanualEnv, config: TeleopConfig | None = None, seed: int = 0):
        self.env = env
        self.config = config or TeleopConfig()
        self.rng = np.random.default_rng(seed)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.bias = np.zeros(2 * ARM_ACTION_DIM)
        self.stats = TeleopStats()
        self.pause_left = 0
        self.retreat_left = 0  # steps left in the current retreat
        self.retreat_dir: dict[str, np.ndarray] = {}
        self._probe_armed = True  # one probe decision per approach
        self.commands: dict[str, ArmCommand] = {}  # the last arm commands (goal_offsets reads them)
        self.intended = np.zeros(2 * ARM_ACTION_DIM, np.float32)
        self.task_reset()

    def task_reset(self) -> None:
        """Per-episode task-script state (subclasses)."""

    def arm_commands(self, env: BimanualEnv) -> dict[str, ArmCommand]:
        raise NotImplementedError

    def contact_reached(self, env: BimanualEnv) -> bool:
        """True at the moment the contact approach first touches (where a human may probe)."""
        return False

    # ----------------------------------------------------------------------------------------
    def act(self, obs=None) -> np.ndarray:
        """The operator's 14-D action for the env's current state."""
        env, cfg = self.env, self.config
        self.stats.steps += 1
        critical = env.critical_latched
        if critical:
            self.stats.critical_steps += 1
        cmds = self.arm_commands(env)
        self.commands = cmds
        action = np.zeros(2 * ARM_ACTION_DIM)
        contact = any(c.contact for c in cmds.values())
        # Probing: at the contact point, sometimes back off along the approach and retry.
        if contact and self.retreat_left == 0 and self._probe_armed and self.contact_reached(env):
            self._probe_armed = False
            if self.stats.retreats < cfg.max_probes and self.rng.random() < cfg.probe_prob:
                self.stats.retreats += 1
                self.retreat_left = int(self.rng.integers(8, 20))
                self.retreat_dir = {}
        if not contact:
            self._probe_armed = True
        if critical and self.pause_left == 0 and self.retreat_left == 0 and self.rng.random() < cfg.pause_prob:
            self.stats.pauses += 1
            self.pause_left = cfg.pause_steps
        for i, side in enumerate(HAND_SIDES):
            cmd = cmds.get(side, ArmCommand())
            a = self._servo(env, side, cmd, critical)
            if self.retreat_left > 0 and cmd.contact:
                a[:3] = self._retreat_delta(env, side, cmd)
            action[i * ARM_ACTION_DIM : (i + 1) * ARM_ACTION_DIM] = a
        if self.retreat_left > 0:
            self.retreat_left -= 1
            if self.retreat_left == 0:
                self._probe_armed = True
        if self.pause_left > 0:
            self.pause_left -= 1
            for i in range(len(HAND_SIDES)):
                action[i * ARM_ACTION_DIM : i * ARM_ACTION_DIM + 6] = 0.0
        # Human noise: a drifting bias (OU process) plus white noise, on the motion dims only.
        decay = np.exp(-env.dt / max(cfg.bias_tau, 1e-6))
        self.bias = decay * self.bias + np.sqrt(1 - decay**2) * cfg.bias_std * self.rng.standard_normal(self.bias.shape)
        noise = self.bias + cfg.noise_std * self.rng.standard_normal(self.bias.shape)
        if contact:
            noise *= cfg.contact_noise
        for i in range(len(HAND_SIDES)):
            noise[i * ARM_ACTION_DIM + 6] = 0.0
        self.intended = np.clip(action, -1.0, 1.0).astype(np.float32)  # the motion before the hand's noise
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32)

    def goal_offsets(self) -> np.ndarray:
        """(12,) float32: per arm (left, right), the operator's last commanded pose relative to the
        drive target: position offset (m, world frame) and rotation error (axis-angle, rad); zero
        where the command holds. It says where the operator wants each hand, the geometry its
        action is the speed-limited servo toward (the VLA's auxiliary pretraining target)."""
        out = np.zeros(2 * 6, np.float32)
        for i, side in enumerate(HAND_SIDES):
            cmd = self.commands.get(side)
            if cmd is None:
                continue
            pos, quat = self.env.target_pose(side)
            if cmd.pos is not None:
                out[6 * i : 6 * i + 3] = np.asarray(cmd.pos) - pos
            if cmd.quat is not None:
                out[6 * i + 3 : 6 * i + 6] = rotation_error(quat, cmd.quat)
        return out

    # Grasping a part from the table (every task's operator). It comes in along the approach axis
    # through a funnel: the stand-off grows with the hand's distance off that axis, so it lines up
    # as it comes in and is never low while off (a hard switch between "hover 4 cm back" and
    # "descend" made states between the two that no demo visits, and a policy cloned from it at
    # C = 10 closed its jaws 1-2 cm off, docs/findings.md, 2026-12-21); and it slows down for the
    # last centimetres, as a person does before closing, so one open-loop chunk cannot carry the
    # hand through the jaws' capture radius.
    GRASP_STANDOFF = 0.04  # m back along the approach axis while far off it
    GRASP_FUNNEL = 4.0  # stand-off (m) per m of off-axis distance
    GRASP_SLOW_ZONE = 0.015  # m from the grasp pose where it slows down
    GRASP_SLOW_SPEED = 0.25  # fraction of the max delta there

    def grasp_command(self, env: BimanualEnv, side: str, body: str, hand_target, quat, back,
                      close_within: float) -> ArmCommand:
        """Move `side`'s hand to `hand_target` (the pose that holds `body`), coming in along `back`
        (unit, from the part towards the wrist), and close once its grasp site is within
        `close_within` of the part's."""
        hand_target, back = np.asarray(hand_target, float), np.asarray(back, float)
        pos, _ = env.hand_pose(side)
        d = pos - hand_target
        off_axis = float(np.linalg.norm(d - (d @ back) * back))
        target = hand_target + min(self.GRASP_STANDOFF, self.GRASP_FUNNEL * off_axis) * back
        close = np.linalg.norm(env.site_pos(f"{side}_grasp") - env.site_pos(f"{body}_grasp")) < close_within
        slow = np.linalg.norm(d) < self.GRASP_SLOW_ZONE
        return ArmCommand(pos=target, quat=quat, grip=1.0 if close else -1.0,
                          speed=self.GRASP_SLOW_SPEED if slow else None)

    def _servo(self, env: BimanualEnv, side: str, cmd: ArmCommand, critical: bool) -> np.ndarray:
        """Proportional servo to the commanded pose with a speed limit, in normalized units.

        It servoes the drive's *target* (the leader pose a person moves), not the measured hand:
        against an obstacle the hand lags its target, and the push force is the drive's spring
        on that lag, so a goal 2 mm into a surface presses with ~12 N (scene.K_POS), not more.
        """
        cfg = self.config
        pos, quat = env.target_pose(side)
        speed = cmd.speed if cmd.speed is not None else (cfg.contact_speed if (critical or cmd.contact) else cfg.free_speed)
        a = np.zeros(ARM_ACTION_DIM)
        if cmd.pos is not None:
            d = cfg.gain * (np.asarray(cmd.pos) - pos) / env.config.max_dpos
            n = np.linalg.norm(d)
            a[:3] = d if n <= speed else d / n * speed
        if cmd.quat is not None:
            r = cfg.gain * rotation_error(quat, cmd.quat) / env.config.max_drot
            n = np.linalg.norm(r)
            rot_speed = max(speed, 0.3)
            a[3:6] = r if n <= rot_speed else r / n * rot_speed
        a[6] = cmd.grip
        return a

    def _retreat_delta(self, env: BimanualEnv, side: str, cmd: ArmCommand) -> np.ndarray:
        """Back off opposite to the approach direction, with a small lateral readjustment."""
        if side not in self.retreat_dir:
            pos, _ = env.hand_pose(side)
            if cmd.away is not None:
                away = np.asarray(cmd.away, dtype=float)
            else:
                away = pos - np.asarray(cmd.pos) if cmd.pos is not None else np.array([0, 0, 1.0])
            away = away / (np.linalg.norm(away) + 1e-9)
            if np.linalg.norm(away) < 0.5:
                away = np.array([0, 0, 1.0])
            self.retreat_dir[side] = away + 0.3 * self.rng.standard_normal(3) * np.array([1, 1, 0])
        step = self.config.probe_retreat / 12 / env.config.max_dpos
        return self.retreat_dir[side] * step
