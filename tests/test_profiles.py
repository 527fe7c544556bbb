"""params.yaml and every profile overlay load into every stage's typed config (a profile typo
would otherwise surface minutes into `dvc exp run`), and the printed overrides are well formed."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rlt.ablations import AblationsConfig
from rlt.autonomy.pipeline import AutonomyConfig
from rlt.baselines.runner import BaselinesConfig
from rlt.config import from_dict
from rlt.data.collect import DemosConfig
from rlt.data.corpus import CorpusConfig
from rlt.eval.vla_eval import EvalBaseConfig
from rlt.profiles import PROFILES_DIR, load_profile, merged, overrides
from rlt.rl.online import TrainOnlineConfig, WarmupConfig
from rlt.vision.pretrain import ResNetPretrainConfig
from rlt.rl_token.finetune import FinetuneConfig
from rlt.vla.recipes import PretrainConfig

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = {"generate_demos": DemosConfig, "generate_corpus": CorpusConfig, "pretrain_vla": PretrainConfig, "pretrain_resnet": ResNetPretrainConfig,
            "finetune_vla": FinetuneConfig, "eval_base": EvalBaseConfig, "warmup": WarmupConfig,
            "train_online": TrainOnlineConfig, "ablations": AblationsConfig, "baselines": BaselinesConfig,
            "autonomy": AutonomyConfig}
PARAMS = yaml.safe_load((ROOT / "params.yaml").read_text())


@pytest.mark.parametrize("profile", [None, *sorted(p.stem for p in PROFILES_DIR.glob("*.yaml"))])
def test_every_section_loads(profile):
    params = PARAMS if profile is None else merged(load_profile(profile), PARAMS)
    for section, cls in SECTIONS.items():
        from_dict(cls, params[section], where=f"{profile or 'params.yaml'}: {section}")


def test_overrides_are_hydra_style():
    params = {"a": {"b": 1, "c": {}}, "l": [1, 2]}
    args = overrides({"a": {"b": 2, "c": {"d": [3, 4]}}, "l": [5]}, params)
    assert args == ["-S", "a.b=2", "-S", "+a.c.d=[3,4]", "-S", "l=[5]"]
    assert merged({"a": {"c": {"d": 1}}}, params) == {"a": {"b": 1, "c": {"d": 1}}, "l": [1, 2]}


def test_bad_baseline_params_name_the_section_and_key():
    from rlt.baselines.runner import BaselinesConfig

    with pytest.raises(ValueError, match=r"baselines\.dsrl.*noise_scal"):
        BaselinesConfig(dsrl={"noise_scal": 1.0})
    with pytest.raises(ValueError, match="hil_serll"):
        BaselinesConfig(run=["hil_serll"])


def test_repro_launches_the_critical_path_first():
    from rlt.repro import launch_priority

    graph = {"demos": set(), "finetune@a": {"demos"}, "finetune@b": {"demos"}, "baselines@x": {"finetune@a"},
             "warmup@b": {"finetune@b"}, "online@b": {"warmup@b"}, "evaluate": {"baselines@x", "online@b"},
             "report": {"evaluate"}}
    order = launch_priority(graph)
    assert order[0] == "demos" and order[-1] == "report"
    assert order.index("finetune@b") < order.index("finetune@a")  # b's chain (warmup, online) is longer
    assert order.index("warmup@b") < order.index("baselines@x")


def test_repro_launches_rlt_runs_before_equally_deep_baselines_and_ablations():
    from rlt.repro import launch_priority

    graph = {"ablations@v-0": set(), "baselines@m-t-0": set(), "train_online@t-0": set(),
             "evaluate": {"ablations@v-0", "baselines@m-t-0", "train_online@t-0"}}
    assert launch_priority(graph) == ["train_online@t-0", "ablations@v-0", "baselines@m-t-0", "evaluate"]
