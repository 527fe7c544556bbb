"""The RL token (Sec. IV-A, Eq. 1-2): an encoder-decoder bottleneck over the VLA's embeddings."""

from rlt.rl_token.model import RLToken, RLTokenConfig, rl_state_token, rl_token_inputs

__all__ = ["RLToken", "RLTokenConfig", "rl_state_token", "rl_token_inputs"]
