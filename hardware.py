"""What the machine offers the optimisation step: whether this CPU multiplies bfloat16 matrices natively
(--precision auto). A leaf module: oe.py, cli.py and the benchmark import it; it imports none of ours."""
from __future__ import annotations

import functools


@functools.cache       # --precision auto asks at every optimisation step; the CPU's flags do not change
def native_bf16_matmuls() -> bool:
    """True where the CPU multiplies bfloat16 matrices natively (Intel AMX-BF16 or AVX512-BF16, which
    oneDNN uses): read from the CPU's flags, so elsewhere (most laptops) bf16 would only be emulated."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = f.read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags
