"""The RL token (Sec. IV-A, Eq. 1-2): an encoder-decoder bottleneck over the VLA's embeddings.

    model       the token's encoder-decoder and its inputs from the VLA
    train       fine-tuning the VLA while training the token (Alg. 1 lines 2-3)
    finetune    the finetune_vla stage's work (config, checkpoints, diagnostics)
    checkpoint  the token's checkpoints, bound to their VLA by content hash
"""

from rlt.rl_token.model import RLToken, RLTokenConfig, rl_state_token, rl_token_inputs

__all__ = ["RLToken", "RLTokenConfig", "rl_state_token", "rl_token_inputs"]
