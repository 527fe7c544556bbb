"""The small stand-in VLA (backbone + flow-matching action expert), its data, policy and training.

Its training loop lives in `rlt.vla.train` and its checkpoints in `rlt.vla.checkpoint` (import
them directly). This package imports nothing above it in the data flow: fine-tuning with the RL
token and the RL token's checkpoints are `rlt.rl_token.{train,finetune,checkpoint}`.
"""

from rlt.vla.dataset import ChunkDataset, collate_chunks, normalization_stats
from rlt.vla.model import VLA, VLAConfig, make_vla
from rlt.vla.policy import VLAPolicy, obs_to_batch

__all__ = ["VLA", "VLAConfig", "make_vla", "ChunkDataset", "collate_chunks", "normalization_stats", "VLAPolicy",
           "obs_to_batch"]
