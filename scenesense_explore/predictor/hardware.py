"""What the CPU can do for the predictor, and which number format that makes native.

The same in-loop prediction takes 0.5-1.3 s on hosts with AVX-512 BF16 or AMX and about 11 s on
a 2-core AVX2-only host: bfloat16 is only fast where the CPU computes it natively, and emulated
(slower than float32) elsewhere. This module reads the CPU's facts (``/proc/cpuinfo``, with
``platform`` fallbacks elsewhere) and torch's view of them, records the environment variables
that restrict the instruction sets oneDNN, ATen and MKL use (how a fast host emulates a slow
one), and decides from both whether bfloat16 is native. Nothing here changes global state.
"""

from __future__ import annotations

import os
import platform
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

CPUINFO = Path("/proc/cpuinfo")
# The ISA flags (as /proc/cpuinfo names them) that decide the predictor's speed.
ISA_FLAGS: tuple[str, ...] = (
    "avx2",
    "avx512f",
    "avx512_bf16",
    "amx_bf16",
    "amx_tile",
    "avx512_vnni",
    "avx_vnni",
)
# Variables that cap the instruction sets the libraries use (DNNL_MAX_CPU_ISA is oneDNN's
# older spelling of ONEDNN_MAX_CPU_ISA; ONEDNN_ wins when both are set, as in oneDNN).
RESTRICTIONS: tuple[str, ...] = (
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
)
# oneDNN's CPU ISA names in increasing order (its docs' ONEDNN_MAX_CPU_ISA values; aliases of
# one level share its rank). bfloat16 is native in oneDNN from AVX512_CORE_BF16 (AVX-512 BF16)
# and through AMX from AVX512_CORE_AMX.
ONEDNN_ISA_RANK: dict[str, int] = {
    "SSE41": 0,
    "AVX": 1,
    "AVX2": 2,
    "AVX2_VNNI": 3,
    "AVX2_VNNI_2": 4,
    "AVX512_CORE": 5,
    "AVX512_CORE_VNNI": 6,
    "AVX512_CORE_BF16": 7,
    "AVX10_1_512": 8,
    "AVX512_CORE_FP16": 8,
    "AVX10_1_512_AMX": 9,
    "AVX512_CORE_AMX": 9,
    "AVX10_1_512_AMX_FP16": 10,
    "AVX512_CORE_AMX_FP16": 10,
    "AVX10_2_512": 11,
    "AVX10_2_512_AMX_2": 12,
    "DEFAULT": 99,
    "ALL": 99,
}
_BF16_AVX512_RANK = ONEDNN_ISA_RANK["AVX512_CORE_BF16"]
_BF16_AMX_RANK = ONEDNN_ISA_RANK["AVX512_CORE_AMX"]


@dataclass(frozen=True)
class CpuFacts:
    """One host's CPU as the predictor sees it.

    ``flags``: the :data:`ISA_FLAGS` the CPU reports (sorted); ``torch_capability``: the
    vector ISA torch's dispatcher runs its own kernels with (``ATEN_CPU_CAPABILITY`` lowers
    it); ``restrictions``: the :data:`RESTRICTIONS` set in the environment, as (name, value).
    """

    model: str
    logical_cores: int
    torch_threads: int
    flags: tuple[str, ...]
    torch_version: str
    onednn_version: str | None
    torch_capability: str
    restrictions: tuple[tuple[str, str], ...] = ()

    def has(self, flag: str) -> bool:
        """Whether the CPU reports ``flag`` (a /proc/cpuinfo name)."""
        return flag in self.flags

    @property
    def onednn_max_isa(self) -> str | None:
        """The cap set on oneDNN's instruction sets, upper-cased, or None."""
        env = dict(self.restrictions)
        value = env.get("ONEDNN_MAX_CPU_ISA") or env.get("DNNL_MAX_CPU_ISA")
        return value.strip().upper() if value else None

    @property
    def bfloat16_isa(self) -> str | None:
        """What computes bfloat16 natively here ("AMX" or "AVX-512 BF16"), None if nothing
        does (the CPU lacks both, or ``ONEDNN_MAX_CPU_ISA`` caps oneDNN below them)."""
        cap = self.onednn_max_isa
        # an unknown value is ignored by oneDNN, so it caps nothing
        rank = ONEDNN_ISA_RANK.get(cap, 99) if cap else 99
        if self.has("amx_bf16") and self.has("amx_tile") and rank >= _BF16_AMX_RANK:
            return "AMX"
        if (self.has("avx512_bf16") or self.has("amx_bf16")) and rank >= _BF16_AVX512_RANK:
            return "AVX-512 BF16"
        return None

    @property
    def bfloat16_native(self) -> bool:
        """Whether bfloat16 matrix products and convolutions run natively (see
        :attr:`bfloat16_isa`); elsewhere bfloat16 is emulated, slower than float32."""
        return self.bfloat16_isa is not None

    @property
    def vector_isa(self) -> str:
        """The widest vector ISA oneDNN may use here, for messages ("AVX-512", "AVX2", ...)."""
        cap = self.onednn_max_isa
        rank = ONEDNN_ISA_RANK.get(cap, 99) if cap else 99
        if self.has("avx512f") and rank >= ONEDNN_ISA_RANK["AVX512_CORE"]:
            return "AVX-512"
        if self.has("avx2") and rank >= ONEDNN_ISA_RANK["AVX2"]:
            return "AVX2"
        return "no AVX2" if not self.has("avx2") else (cap or "unknown")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict, with the derived bfloat16 verdict."""
        out = asdict(self)
        out["flags"] = list(self.flags)
        out["restrictions"] = dict(self.restrictions)
        out["bfloat16_native"] = self.bfloat16_native
        out["bfloat16_isa"] = self.bfloat16_isa
        return out


def parse_cpuinfo(text: str) -> tuple[str, int, tuple[str, ...]]:
    """(model name, logical processors, the :data:`ISA_FLAGS` present) from /proc/cpuinfo
    text. The model name falls back to ARM's "Hardware"/"CPU part" fields, then ""."""
    model, count, flags = "", 0, set()
    fallback = ""
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        key, value = key.strip().lower(), value.strip()
        if key == "processor":
            count += 1
        elif key == "model name" and not model:
            model = value
        elif key in ("hardware", "cpu part") and not fallback:
            fallback = value
        elif key in ("flags", "features"):
            flags.update(value.split())
    present = tuple(f for f in ISA_FLAGS if f in flags)
    return model or fallback, count, present


def onednn_version(config_text: str | None = None) -> str | None:
    """oneDNN's version as torch was built with it ("3.12.0"), parsed from
    ``torch.__config__.show()``; None when torch has no oneDNN."""
    if config_text is None:
        if not torch.backends.mkldnn.is_available():
            return None
        config_text = torch.__config__.show()
    found = re.search(r"(?:MKL-DNN|oneDNN)\D*v?(\d+(?:\.\d+)+)", config_text)
    return found.group(1) if found else None


def restrictions(environ: Mapping[str, str] | None = None) -> tuple[tuple[str, str], ...]:
    """The ISA-capping variables of :data:`RESTRICTIONS` set in ``environ`` (default: this
    process's environment)."""
    environ = os.environ if environ is None else environ
    return tuple((name, environ[name]) for name in RESTRICTIONS if environ.get(name))


def cpu_facts(cpuinfo: str | None = None, environ: Mapping[str, str] | None = None) -> CpuFacts:
    """This host's :class:`CpuFacts`. ``cpuinfo`` replaces /proc/cpuinfo's text and
    ``environ`` the environment (for tests); without /proc/cpuinfo the model comes from
    ``platform`` and no ISA flags are known (so bfloat16 counts as emulated)."""
    if cpuinfo is None:
        try:
            cpuinfo = CPUINFO.read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    model, count, flags = parse_cpuinfo(cpuinfo)
    return CpuFacts(
        model=model or platform.processor() or platform.machine() or "unknown",
        logical_cores=count or os.cpu_count() or 1,
        torch_threads=torch.get_num_threads(),
        flags=flags,
        torch_version=torch.__version__,
        onednn_version=onednn_version(),
        torch_capability=torch.backends.cpu.get_cpu_capability(),
        restrictions=restrictions(environ),
    )


def bfloat16_native(facts: CpuFacts | None = None) -> bool:
    """Whether this host (or ``facts``) computes bfloat16 natively: AVX-512 BF16 or AMX
    present and ``ONEDNN_MAX_CPU_ISA`` not capping oneDNN below them (AVX2 or lower, say)."""
    return (facts or cpu_facts()).bfloat16_native
