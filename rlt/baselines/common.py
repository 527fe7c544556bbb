"""Pieces every baseline shares: env/operator override checks, the train-then-evaluate
schedule (RLT's: training episodes from the critical-phase reset, an intermediate evaluation
round every `eval_every` episodes, and a final round after the last), and the fair protocol of
issue 19, taken from RLT's own config so that there is one definition of each:

    seeds      every round uses rlt.rl.online.evaluation_seeds: eval_base's fixed episodes (an
               intermediate round of n uses the first n);
    counts     the final round has `final_eval_episodes` (default FINAL_EVAL_EPISODES = RLT's
               final round = eval_base's 50 critical-phase episodes). Every baseline trains and
               is evaluated from the critical-phase reset only, so its final round has no
               full-task part (RLT's has one only where its schedule has full-task episodes);
    cadence    the base VLA re-plans every BASE_EXECUTE_STEPS = train_online.execute_steps (10,
               eval_base's and RLT's reference cadence; tests/test_rl_protocol.py keeps those equal);
    states     the per-feature state standardizer (rlt.rl.networks.StateStandardizer) is fitted on
               `data_states` of the data available before learning starts.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from rlt.envs.base import EnvConfig
from rlt.envs.teleop import TeleopConfig
from rlt.rl.online import (_ENV_KEYS, _TELEOP_KEYS, TRAIN_SEED_BASE, TrainOnlineConfig, _check_overrides,
                           episode_row, evaluation_seeds)

# The same override checks as train_online's (one definition, in rlt/rl/online.py).
ENV_KEYS, TELEOP_KEYS, check_overrides = _ENV_KEYS, _TELEOP_KEYS, _check_overrides
# RLT's defaults, read from its config rather than restated (the class attributes of the dataclass)
BASE_EXECUTE_STEPS = TrainOnlineConfig.execute_steps  # base-VLA chunk prefix before re-planning (10)
FINAL_EVAL_EPISODES = TrainOnlineConfig.final_eval_episodes  # critical-phase episodes of the final round (50)
EVAL_SETTING = "critical"  # where every baseline is trained and evaluated


def check_env_teleop(cls_name: str, env: dict, teleop: dict) -> None:
    """Unknown or invalid `env` / `teleop` override keys stop the config, naming them."""
    check_overrides(f"{cls_name}.env", env, ENV_KEYS)
    check_overrides(f"{cls_name}.teleop", teleop, TELEOP_KEYS)
    EnvConfig(**env)
    TeleopConfig(**teleop)


def round_seeds(final: bool, eval_episodes: int, final_eval_episodes: int) -> list[int]:
    """Env seeds of an evaluation round: the final round's `final_eval_episodes` or an intermediate
    round's `eval_episodes`, both the first of eval_base's fixed critical-phase seeds."""
    return evaluation_seeds(EVAL_SETTING, final_eval_episodes if final else eval_episodes)


def data_states(d: dict[str, np.ndarray]) -> np.ndarray:
    """The states x a replay's transitions visit (`d` = its fields: x, next_x, terminal): every x
    and the next_x of the transitions that do not terminate. After a termination next_x is never
    read and may be a placeholder (zeros in rlt.rl.replay), which would bias the statistics."""
    return np.concatenate([d["x"], d["next_x"][np.asarray(d["terminal"]) == 0]]).astype(np.float32)


def train_and_evaluate(method: str, task: str, seed: int, s: dict, episodes: int, eval_every: int,
                       eval_episodes: int, train_episode: Callable[[int], dict], eval_episode: Callable[[int], dict],
                       cum: Callable[[], dict], status: Callable[[], str], log: Callable[[str], None],
                       progress: Callable[[], None] | None = None, final_eval_episodes: int = FINAL_EVAL_EPISODES
                       ) -> None:
    """Run training episodes s["episode"].. `episodes`-1 (`train_episode(env_seed)` -> row) with
    evaluation rounds (`eval_episode(env_seed)` -> row; `eval_episodes` each, the final one after the
    last episode `final_eval_episodes`), appending to s["rows"] / s["eval_rows"] in the shared
    schema; s["robot_steps"] counts training steps; `progress()` after each episode."""
    while s["episode"] < episodes:
        ep = s["episode"]
        row = train_episode(TRAIN_SEED_BASE + 10_000 * seed + ep)
        s["robot_steps"] += row["steps"]
        s["rows"].append(episode_row(task, method, seed, ep, "train", row) | cum())
        s["episode"] = ep + 1
        log(f"{method} {task}/{seed} ep {ep}: success={row['success']} steps={row['steps']} "
            f"interventions={row['interventions']} {status()}")
        final = s["episode"] == episodes
        if s["episode"] % eval_every == 0 or final:
            ev = [episode_row(task, method, seed, i, "eval", eval_episode(es)) | {"train_episode": s["episode"]} | cum()
                  for i, es in enumerate(round_seeds(final, eval_episodes, final_eval_episodes))]
            s["eval_rows"] += ev
            log(f"{method} {task}/{seed} eval after {s['episode']} episodes{' (final)' if final else ''}: success "
                f"{sum(r['success'] for r in ev)}/{len(ev)}, mean steps "
                f"{np.mean([r['steps'] for r in ev]) if ev else float('nan'):.0f}")
        if progress:
            progress()
