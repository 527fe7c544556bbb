"""The small stand-in VLA (backbone + flow-matching action expert), its data, policy and training.

Training loops live in `rlt.vla.train` and checkpoints in `rlt.vla.checkpoint` (import them
directly; they also use `rlt.rl_token`).
"""

from rlt.vla.dataset import ChunkDataset, collate_chunks, normalization_stats
from rlt.vla.model import VLA, VLAConfig, make_vla
from rlt.vla.policy import VLAPolicy, obs_to_batch

__all__ = ["VLA", "VLAConfig", "make_vla", "ChunkDataset", "collate_chunks", "normalization_stats", "VLAPolicy",
           "obs_to_batch"]
