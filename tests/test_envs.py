"""Every registered task: compiles, steps cleanly, validates actions, is deterministic, and its
success detector agrees with the teleoperator (fires) and a do-nothing policy (never fires).
The difficulty is pinned too: a blind plunge fails (by damage), a lateral servo without yaw
is clearly below the operator, the operator's rates hold, the detectors tell set states apart."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from conftest import ALL_TASKS, require_task
from rlt.envs import make_env, make_teleop
from rlt.eval import probes
from rlt.envs.base import ACTION_DIM, CAMERAS, SETTINGS
from rlt.envs.registry import gym_id

STEPS_1S = 50


def noisy_actions(seed: int, n: int) -> np.ndarray:
    """Smoothly drifting random actions (a random walk) plus white noise, in [-1, 1]."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0, 0.3, (n, ACTION_DIM)), axis=0)
    return np.clip(np.tanh(walk) + rng.normal(0, 0.3, (n, ACTION_DIM)), -1, 1).astype(np.float32)


def warnings_of(env) -> dict[int, int]:
    return {i: int(w.number) for i, w in enumerate(env.data.warning) if w.number}


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("task", ALL_TASKS)
def test_steps_cleanly_under_noisy_actions(task, setting):
    require_task(task)
    env = make_env(task, setting, render=False)
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        assert obs["proprio"].shape == (28,) and np.all(np.isfinite(obs["proprio"]))
        assert info["setting"] == setting
        # Keep stepping past termination too: physics must stay sane whatever the policy does.
        for a in noisy_actions(seed, STEPS_1S):
            obs, reward, terminated, truncated, info = env.step(a)
            assert np.all(np.isfinite(obs["proprio"])), f"{task}/{setting}: NaN in proprio at step {info['step']}"
        assert np.all(np.isfinite(env.data.qpos)) and np.all(np.isfinite(env.data.qvel))
        assert warnings_of(env) == {}, f"{task}/{setting} seed {seed}: MuJoCo warnings {warnings_of(env)}"
    env.close()


@pytest.mark.parametrize("task", ALL_TASKS)
def test_invalid_actions_raise_and_out_of_range_are_clipped(task):
    require_task(task)
    env = make_env(task, "critical", render=False)
    env.reset(seed=0)
    for bad in (np.nan, np.inf, -np.inf):
        a = np.zeros(ACTION_DIM)
        a[3] = bad
        with pytest.raises(ValueError):
            env.step(a)
    with pytest.raises(ValueError):
        env.step(np.zeros(ACTION_DIM - 1))
    big = 3.0 * noisy_actions(2, 10)
    clipped_env = make_env(task, "critical", render=False)
    env.reset(seed=3)
    clipped_env.reset(seed=3)
    for a in big:
        o1 = env.step(a)[0]
        o2 = clipped_env.step(np.clip(a, -1, 1))[0]
        np.testing.assert_array_equal(o1["proprio"], o2["proprio"])


@pytest.mark.parametrize("task", ALL_TASKS)
def test_same_seed_same_trajectory(task):
    require_task(task)
    actions = noisy_actions(5, 30)

    def rollout(setting, seed, render, n):
        env = make_env(task, setting, render=render, image_size=32)
        obs, _ = env.reset(seed=seed)
        traj = [obs]
        for a in actions[:n]:
            traj.append(env.step(a)[0])
        env.close()
        return traj

    for setting in SETTINGS:
        a, b = rollout(setting, 7, False, 30), rollout(setting, 7, False, 30)
        np.testing.assert_array_equal(np.stack([o["proprio"] for o in a]), np.stack([o["proprio"] for o in b]))
        other = rollout(setting, 8, False, 0)
        if setting == "critical":  # the critical reset is randomized: another seed, another start
            assert not np.array_equal(a[0]["proprio"], other[0]["proprio"])
    a, b = rollout("critical", 7, True, 3), rollout("critical", 7, True, 3)
    for oa, ob in zip(a, b):
        np.testing.assert_array_equal(oa["proprio"], ob["proprio"])
        for cam in CAMERAS:
            assert oa[cam].shape == (32, 32, 3) and oa[cam].dtype == np.uint8
            np.testing.assert_array_equal(oa[cam], ob[cam])


def run_episode(env, policy, seed: int, setting: str = "critical", max_steps: int | None = None) -> dict:
    """Roll out `policy(env, obs) -> action` from a seeded reset; the last info."""
    obs, info = env.reset(seed=seed, options={"setting": setting})
    for _ in range(min(env.time_limit_steps, max_steps or env.time_limit_steps)):
        obs, reward, terminated, truncated, info = env.step(policy(env, obs))
        if terminated or truncated:
            break
    return info


def teleop_policy(seed: int):
    tel = {}

    def act(env, obs):
        if "t" not in tel:
            tel["t"] = make_teleop(env, seed=seed)
        return tel["t"].act(obs)

    return act


# Seeds of the difficulty tests: not the ones any reported number uses (eval seeds start at 0).
DIFFICULTY_SEEDS = range(5000, 5020)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_teleop_success_rates(task):
    """The operator still succeeds in >= 90 % of critical and >= 80 % of full-task episodes
    (10 and 5 here; `demos_report` measures 50 of each)."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    crit = [run_episode(env, teleop_policy(s), s)["success"] for s in range(5000, 5010)]
    full = [run_episode(env, teleop_policy(s), s, "full")["success"] for s in range(5000, 5005)]
    assert sum(crit) >= 9, f"{task}: teleop critical success {sum(crit)}/10"
    assert sum(full) >= 4, f"{task}: teleop full-task success {sum(full)}/5"


def push_only(env, obs):
    return probes.push_only(env)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_blind_plunge_fails(task):
    """A push-only policy succeeds in under 5 % of critical resets (40 here: at most 1), and on
    the connectors it fails by damage, not by timing out: the force is what breaks them (charger:
    80 of 100 other resets; the rest stop on the strip's housing beside the face)."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    # 4 s is long past where a constant push settles (blocked, damaged or through in < 1.5 s).
    infos = [run_episode(env, push_only, s, max_steps=200) for s in range(5000, 5040)]
    assert sum(i["success"] for i in infos) <= 1, f"{task}: a blind plunge seated {sum(i['success'] for i in infos)}/40"
    if task in ("ethernet", "charger"):
        damaged = sum(i["failure_reason"] in ("bent_pins", "cracked_latch", "bent_prongs") for i in infos)
        assert damaged >= 25, f"{task}: only {damaged}/40 plunges ended in damage: {[i['failure_reason'] for i in infos]}"


def lateral_servo(env, obs):
    return probes.lateral_servo(env)


@pytest.mark.parametrize("task", ["ethernet", "charger"])
def test_lateral_servo_without_yaw_is_clearly_worse_than_the_operator(task):
    require_task(task)
    env = make_env(task, "critical", render=False)
    servo = sum(run_episode(env, lateral_servo, s)["success"] for s in DIFFICULTY_SEEDS[:10])
    assert servo <= 5, f"{task}: a lateral servo without yaw seated {servo}/10 (the teleop: >= 9/10)"


def test_damage_is_named_and_ends_the_episode():
    """Ethernet pressed on the rim, misaligned, bends the pins; the reason is in info."""
    require_task("ethernet")
    env = make_env("ethernet", "critical", render=False)
    info = run_episode(env, push_only, 5000)
    assert info["failure"] and info["failure_reason"] in ("bent_pins", "cracked_latch")
    assert info["part_force"] > 15.0


def test_a_slow_misaligned_press_is_a_jam_not_damage():
    """Ethernet held 3 mm off the mouth and lowered at the operator's contact speed onto the rim:
    the blocked push saturates (~30 N) below RIM_N, so the episode goes on (a policy can back off
    and retry), while the full-speed plunge above still bends the pins."""
    require_task("ethernet")
    env = make_env("ethernet", "critical", render=False)

    def offset_press(env, obs):
        w = probes.opening_offset(env) - np.array([np.cos(env.port_yaw), np.sin(env.port_yaw)]) * 0.003  # 3 mm off
        a = np.zeros(14)
        a[6] = a[13] = 1.0
        a[7:9] = np.clip(-w / env.config.max_dpos, -0.2, 0.2)
        a[9] = -0.2 if np.hypot(*w) < 0.0005 else 0.0
        return a

    peak = 0.0
    obs, info = env.reset(seed=5000)
    for _ in range(250):
        obs, _, terminated, truncated, info = env.step(offset_press(env, obs))
        peak = max(peak, info["part_force"])
        assert not terminated, info["failure_reason"]
    assert info["task_state"]["tip_depth"] > -0.001 and peak > 20.0, (info["task_state"], peak)  # on the rim, pressing


# task -> a lateral offset where the operator's old step went down and the funnel does not (the
# opening itself: rlt.vla.perception.OPENINGS)
FUNNEL_TASKS = {"ethernet": 0.0025, "charger": 0.0015}


@pytest.mark.parametrize("task", sorted(FUNNEL_TASKS))
def test_connector_operator_aligns_before_it_descends(task):
    """The operator's funnel: found ~1 cm above the opening and a few mm off its axis, it corrects
    sideways and does not go lower (before the funnel its step there was nearly all descent, which
    left the plug low and off: what its cloned policies pressed on the rim)."""
    import mujoco

    require_task(task)
    from rlt.vla.perception import OPENINGS, move_opening

    _, xy_attr, yaw_attr, height = OPENINGS[task]
    offset = FUNNEL_TASKS[task]
    env = make_env(task, "critical", render=False)
    obs, info = env.reset(seed=5000)
    tel = make_teleop(env, seed=5000)
    if task == "charger":
        tel.aim_xy, tel.aim_yaw = np.zeros(2), 0.0  # no perception error: it aims at the socket
    while height(env) > 0.01:
        obs, _, terminated, truncated, info = env.step(tel.act(obs))
        assert not (terminated or truncated), info
    # Move the opening so that the tip (centre) is `offset` off its axis; what the operator reads moves with it.
    yaw = getattr(env, yaw_attr)
    centre = np.asarray(getattr(env, xy_attr)) + probes.opening_offset(env)  # the tip (centre), world xy
    move_opening(env, centre - np.array([np.cos(yaw), np.sin(yaw)]) * offset - getattr(env, xy_attr), 0.0)
    mujoco.mj_forward(env.model, env.data)
    if task == "charger":
        tel.committed, tel.settled = False, 0  # not yet aligned, so not committed to the descent
    cmd = tel.arm_commands(env)["right"]
    hand, _ = env.target_pose("right")
    assert cmd.pos[2] - hand[2] > -0.001, f"commands {1e3 * (cmd.pos[2] - hand[2]):.1f} mm of descent while off"
    assert np.hypot(*(cmd.pos[:2] - hand[:2])) > 0.001  # and it goes sideways, toward the opening


@pytest.mark.parametrize("task", ["ethernet", "charger"])
def test_operator_probes_only_at_the_opening(task):
    """The operator's probe (a retreat at the contact approach) starts only near the port or socket:
    on the full task's stand the connector sits lower than the opening, and a test on height alone
    made the operator back off into the stand right after the grasp (charger: pushing down for
    10-18 steps, up to max_probes times), a stall its clones could not leave."""
    require_task(task)
    env = make_env(task, "full", render=False)
    starts = []
    for seed in (7_000_001, 7_000_003):  # both probed at the stand before the fix
        obs, info = env.reset(seed=seed)
        tel = make_teleop(env, seed=seed)
        before = 0
        while True:
            a = tel.act(obs)
            if tel.retreat_left > before:
                starts.append(info["phase"])
            before = tel.retreat_left
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        assert info["success"], (task, seed, info)
    assert starts and set(starts) == {"critical"}, f"{task}: probes began in phases {starts}"


def _screw_press_while_turning(steps: int = 60):
    """Engaged by the operator, then pushed with the drive's full force while turning:
    (peak low-passed push, turns gained, the last info)."""
    env = make_env("screw", "critical", render=False)
    obs, _ = env.reset(seed=5001)
    tel = make_teleop(env, seed=5001)
    for _ in range(env.time_limit_steps):
        if env.engaged:
            break
        obs, *_ = env.step(tel.act(obs))
    assert env.engaged
    a_axis = env.screw_axis()
    peak, turns0, info = 0.0, env.task_state()["turns"], {}
    for _ in range(steps):
        a = np.zeros(ACTION_DIM)
        a[6] = a[13] = 1.0
        a[7:10] = -a_axis  # full push along the screw axis
        a[10:13] = -0.5 * a_axis  # and turn
        _, _, terminated, _, info = env.step(a)
        peak = max(peak, env.press)
        if terminated:
            break
    return peak, env.task_state()["turns"] - turns0, info


def test_screw_steady_press_while_turning_is_not_damage(monkeypatch):
    """The blocked push saturates (~31 N) above the old 25 N limit and below OVERLOAD_FORCE, so the
    episode goes on (a chunk that presses while it turns is not a failure before it ends); with the
    limit put under that push, the same press strips the head (the overload check still works)."""
    require_task("screw")
    from rlt.envs.tasks import screw

    peak, turned, info = _screw_press_while_turning()
    assert info["failure_reason"] is None, info["failure_reason"]
    assert 25.0 < peak < screw.OVERLOAD_FORCE, peak
    assert turned > 0  # it did turn the screw while pressing
    monkeypatch.setattr(screw, "OVERLOAD_FORCE", 25.0)
    _, _, info = _screw_press_while_turning()
    assert info["failure_reason"] == "stripped", info["failure_reason"]


def _seated(task: str, seed: int = 5002):
    """An env in which the operator has just succeeded."""
    env = make_env(task, "critical", render=False)
    info = run_episode(env, teleop_policy(seed), seed)
    assert info["success"], f"{task}: teleop failed on seed {seed}"
    return env


@pytest.mark.parametrize("task", ALL_TASKS)
def test_detectors_on_set_states(task):
    """is_success / failure_reason on states a detector must tell apart: seated, dropped (the
    gripper opened long enough), a hand under the table, and the untouched critical reset."""
    require_task(task)
    env = _seated(task)
    assert env.is_success() and env.failure_reason() is None
    env.reset(seed=5003)
    assert not env.is_success() and env.failure_reason() is None  # the untouched critical reset: neither
    still = np.zeros(ACTION_DIM)
    for _ in range(20):  # open both grippers: the part drops after the jaws' travel
        _, _, terminated, _, info = env.step(still)
        if terminated:
            break
    assert info["failure_reason"] == "dropped", info["failure_reason"]
    env.reset(seed=5003)
    env.set_hand_pose("left", [0.0, 0.0, -0.05])
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    assert env.failure_reason() == "hand_under_table"


def test_gripper_release_takes_time():
    """One step of "open" does not drop the part (a real gripper travels); 0.3 s of it does."""
    require_task("ethernet")
    env = make_env("ethernet", "critical", render=False)
    env.reset(seed=5004)
    hold = np.zeros(ACTION_DIM)
    hold[6] = hold[13] = 1.0
    env.step(np.zeros(ACTION_DIM))
    env.step(hold)
    assert env.is_grasped("plug")
    for _ in range(15):  # the jaws open below the release point in ~0.2 s
        env.step(np.zeros(ACTION_DIM))
    assert not env.is_grasped("plug")


@pytest.mark.parametrize("task", ["ethernet", "charger"])
def test_near_miss_at_the_mouth_is_neither(task):
    """The part at the mouth, not yet in: not seated, not failed; a seated part lifted 1.5 mm
    (deep, aligned, but short of the latch or the springs' grip): not a success either."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    obs, _ = env.reset(seed=5006)
    tel = make_teleop(env, seed=5006)
    for _ in range(env.time_limit_steps):
        obs, _, terminated, _, info = env.step(tel.act(obs))
        if info["task_state"]["tip_depth"] > -0.002 or terminated:
            break
    assert -0.002 < info["task_state"]["tip_depth"] < 0.002, info["task_state"]  # at the mouth
    assert not env.is_success() and env.failure_reason() is None
    env = _seated(task)
    assert env.is_success()
    # Lift the seated part 1.5 mm: deep, aligned, but short of the latch / the springs' grip.
    for _ in range(15):
        a = np.zeros(ACTION_DIM)
        a[6] = a[13] = 1.0
        a[9] = 0.05
        env.step(a)
    assert not env.is_success() and env.failure_reason() is None


@pytest.mark.parametrize("task", ALL_TASKS)
def test_extreme_actions_stay_finite_and_warning_free(task):
    """Bang-bang actions at the limits (every dim at +-1, switching each step) for 2 s."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    env.reset(seed=5005)
    rng = np.random.default_rng(0)
    for _ in range(100):
        a = rng.choice([-1.0, 1.0], ACTION_DIM)
        obs, _, _, _, info = env.step(a)
        assert np.all(np.isfinite(obs["proprio"]))
    assert np.all(np.isfinite(env.data.qpos)) and warnings_of(env) == {}


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("task", ALL_TASKS)
def test_do_nothing_never_succeeds(task, setting):
    require_task(task)
    env = make_env(task, setting, render=False)
    env.reset(seed=0)
    still = np.zeros(ACTION_DIM, np.float32)
    still[6] = still[13] = 1.0  # grippers closed: hold whatever is held, move nothing
    for step in range(env.time_limit_steps):
        _, reward, terminated, truncated, info = env.step(still)
        assert not info["success"] and reward == 0.0, f"{task}/{setting}: success without acting at step {step}"
        if terminated:
            break
    assert truncated or terminated


@pytest.mark.parametrize("task", ALL_TASKS)
def test_gymnasium_make(task):
    require_task(task)
    env = gymnasium.make(gym_id(task), render=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and "success" in info
    env.close()


def test_gym_id_names():
    assert gym_id("ethernet") == "rlt/Ethernet-v0"
    assert gym_id("zip_tie") == "rlt/ZipTie-v0"


@pytest.mark.parametrize("task", ALL_TASKS)
def test_teleop_takes_over_mid_episode(task):
    """The operator is the intervention source: after 0.4 s of random flailing (grippers closed,
    so nothing is dropped on purpose) it takes over from that state and still succeeds."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    rng = np.random.default_rng(7)
    env.reset(seed=3)
    for _ in range(20):
        a = rng.uniform(-0.5, 0.5, 14)
        a[6] = a[13] = 1.0
        _, _, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
    tel = make_teleop(env, seed=3)
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(tel.act())
    assert info["success"], f"{task}: teleop did not recover (failure={info['failure']}, step={info['step']})"


def test_evaluation_rows_say_where_and_how_episodes_end():
    """rlt.eval.rollout rows carry the outcome (success / timeout / failure name), the furthest
    phase and whether the critical-phase detector handed over; episode_ends counts them."""
    import pandas as pd

    from rlt.eval.metrics import episode_ends
    from rlt.eval.rollout import run_episode as rollout_episode

    require_task("ethernet")
    env = make_env("ethernet", "critical", render=False)

    class Push:
        def reset(self, seed=None):
            pass

        def act(self, obs):
            return push_only(env, obs)

    class Teleop:
        def reset(self, seed=None):
            self.tel = make_teleop(env, seed=seed)

        def act(self, obs):
            return self.tel.act(obs)

    rows = [rollout_episode(env, Push(), 5000), rollout_episode(env, Teleop(), 5001, "full")]
    assert rows[0]["outcome"] in ("bent_pins", "cracked_latch") and rows[0]["furthest_phase"] == "critical"
    assert rows[1]["outcome"] == "success" and rows[1]["handed_over"] and rows[1]["furthest_phase"] == "critical"
    ends = episode_ends(pd.DataFrame(rows))
    assert ends["full"]["outcomes"] == {"success": 1} and ends["critical"]["handover_rate"] == 1.0


@pytest.mark.parametrize("task", ["ethernet", "charger"])
def test_jaws_square_a_flat_sided_part(task):
    """Closing on a plug turned 25 deg and 3 mm off-centre in the jaws leaves it square and
    centred in the hand (flat pads cannot hold it askew); turned 60 deg, the jaws meet its
    corners and do not take hold."""
    require_task(task)
    import mujoco

    from rlt.envs.geometry import axis_angle_to_quat, quat_mul, quat_rotate

    for turn, holds in ((25.0, True), (60.0, False)):
        env = make_env(task, "full", render=False)
        env.reset(seed=3)
        hand_q = quat_mul(env.body_quat("plug"), axis_angle_to_quat([0, 0, np.radians(turn)]))
        site = env._grasp_site[env._side_of("plug")]
        target = env.site_pos("plug_grasp") + quat_rotate(hand_q, [0.003, 0, 0])
        env.set_hand_pose("right", target - quat_rotate(hand_q, env.model.site_pos[site]), hand_q)
        mujoco.mj_forward(env.model, env.data)
        env._sync_targets_to_hands()
        close = np.zeros(ACTION_DIM)
        close[13] = 1.0
        for _ in range(25):
            env.step(close)
        assert env.is_grasped("plug") == holds, turn
        if holds:
            rel_pos, rel_quat = env.relative_pose("plug")
            plug_x = quat_rotate(rel_quat, [1.0, 0, 0])
            assert np.degrees(np.arccos(np.clip(plug_x[0], -1, 1))) < 1.0
            assert abs(rel_pos[0]) < 3e-4
