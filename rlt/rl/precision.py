"""Which floating-point precision the RLT actor-critic runs in (issue 19).

fp32 is the default everywhere, so results do not depend on which CPU made them. bf16 autocast
is opt-in (`RLTConfig.bf16_autocast`) and only taken where the CPU runs bf16 natively: measured
here (2026-12-18) it was ~1.5x faster on a CPU with native bf16 but 12x slower on an AVX2-only
AMD EPYC (2.8 against 35 critic updates/s), where torch emulates it. Elsewhere the request is
refused with a warning and the agent runs fp32.
"""

from __future__ import annotations

import functools
import platform
import warnings

import torch


def cpu_capability() -> str:
    """torch's CPU kernel capability ("AVX2", "AVX512", ...) plus the bf16 units it sees, e.g.
    "AVX512+AVX512_BF16+AMX": the line every speed figure in benchmarks/ is printed beside."""
    cap = torch.backends.cpu.get_cpu_capability()
    extra = [name for name, ok in (("AVX512_BF16", _probe("_is_avx512_bf16_supported")),
                                   ("AMX", _probe("_is_amx_tile_supported")),
                                   ("ARM_BF16", _arm_bf16())) if ok]
    return "+".join([cap, *extra])


def _probe(name: str) -> bool:
    fn = getattr(torch.cpu, name, None)  # private helpers of torch.cpu (torch >= 2.1)
    try:
        return bool(fn()) if fn is not None else False
    except Exception:  # noqa: BLE001 - an odd platform: no native bf16 claimed
        return False


def _arm_bf16() -> bool:
    if platform.machine().lower() not in ("aarch64", "arm64"):
        return False
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("Features") and " bf16" in line for line in f)
    except OSError:
        return False


@functools.lru_cache(maxsize=1)
def native_bf16() -> bool:
    """True if this CPU has bf16 arithmetic units (AVX512_BF16, AMX or Arm's BF16 extension)."""
    return _probe("_is_avx512_bf16_supported") or _probe("_is_amx_tile_supported") or _arm_bf16()


def resolve_bf16(requested: bool, who: str = "RLTAgent") -> bool:
    """Whether to run bf16 autocast: only if `requested` and the CPU has native bf16; a request
    on a CPU without it warns (naming the key) and gives fp32."""
    if not requested:
        return False
    if native_bf16():
        return True
    warnings.warn(f"{who}: bf16_autocast is true but this CPU ({cpu_capability()}) has no native bf16 "
                  f"(AVX512_BF16/AMX): autocast would run ~12x slower here; running fp32 instead. "
                  f"Set train_online.rlt.bf16_autocast: false to silence this.", RuntimeWarning, stacklevel=3)
    return False
