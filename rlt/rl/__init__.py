"""Online RL core of RLT (Sec. IV-B): config, actor/critic networks, stride-2 chunk replay, agent.

Independent of the env and the VLA: it sees the RL state x (RL token + proprio) and action /
reference chunks as arrays.
"""

from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.replay import ChunkReplayBuffer

__all__ = ["RLTAgent", "RLTConfig", "ChunkReplayBuffer"]
