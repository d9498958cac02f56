"""The CPU's facts, the native-bfloat16 rule, and the execution path a predictor picks by them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from scenesense_explore.predictor import hardware
from scenesense_explore.predictor.hardware import (
    ISA_FLAGS,
    ONEDNN_ISA_RANK,
    CpuFacts,
    cpu_facts,
    onednn_version,
    parse_cpuinfo,
)

_SPR_FLAGS = "fpu sse2 avx avx2 avx512f avx_vnni avx512_bf16 avx512_vnni amx_bf16 amx_tile amx_int8"
SAPPHIRE = f"""processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: {_SPR_FLAGS}

processor\t: 1
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: {_SPR_FLAGS}
"""
EPYC = """processor\t: 0
model name\t: AMD EPYC 7B12
flags\t\t: fpu sse sse2 avx avx2 fma
processor\t: 1
model name\t: AMD EPYC 7B12
flags\t\t: fpu sse sse2 avx avx2 fma
"""
ARM = """processor\t: 0
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 bf16
CPU part\t: 0xd0c
"""


def facts(flags: tuple[str, ...], **env: str) -> CpuFacts:
    """Facts of a made-up host with ``flags`` and the ISA-capping variables ``env``."""
    return CpuFacts(
        model="test",
        logical_cores=2,
        torch_threads=2,
        flags=tuple(f for f in ISA_FLAGS if f in flags),
        torch_version=torch.__version__,
        onednn_version="3.12.0",
        torch_capability="AVX512",
        restrictions=hardware.restrictions(env),
    )


def test_cpuinfo_parsing_reads_the_model_cores_and_the_flags_that_matter():
    model, cores, flags = parse_cpuinfo(SAPPHIRE)
    assert (model, cores) == ("Intel(R) Xeon(R) Platinum 8480+", 2)
    assert flags == ISA_FLAGS  # all of them, in ISA_FLAGS' order; amx_int8 is not one
    assert parse_cpuinfo(EPYC) == ("AMD EPYC 7B12", 2, ("avx2",))
    assert parse_cpuinfo(ARM) == ("0xd0c", 1, ())  # ARM's bf16 is not an x86 flag
    assert parse_cpuinfo("") == ("", 0, ())


def test_facts_from_fake_cpuinfo_and_environment_record_the_restrictions():
    env = {"ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "PATH": "/bin"}
    got = cpu_facts(SAPPHIRE, env)
    assert got.model == "Intel(R) Xeon(R) Platinum 8480+" and got.logical_cores == 2
    assert got.restrictions == (("ONEDNN_MAX_CPU_ISA", "AVX2"), ("MKL_ENABLE_INSTRUCTIONS", "AVX2"))
    assert got.torch_threads == torch.get_num_threads() and got.torch_version == torch.__version__
    assert not got.bfloat16_native and got.vector_isa == "AVX2"
    row = got.to_dict()
    assert row["restrictions"] == dict(got.restrictions) and row["bfloat16_native"] is False
    assert cpu_facts(SAPPHIRE, {}).bfloat16_isa == "AMX"
    assert cpu_facts("", {}).model  # platform's fallback names something
    assert cpu_facts("", {}).logical_cores >= 1


def test_onednn_version_is_parsed_from_torch_config_text():
    assert onednn_version("  - Intel(R) MKL-DNN v3.12.0 (Git Hash 80afa71)") == "3.12.0"
    assert onednn_version("  - oneDNN v3.7.1 (Git Hash abc)") == "3.7.1"
    assert onednn_version("no such library") is None
    if torch.backends.mkldnn.is_available():
        assert onednn_version() is not None


def test_bfloat16_is_native_only_with_the_isa_and_no_cap_below_it(monkeypatch):
    bf16, amx = ("avx2", "avx512f", "avx512_bf16"), ("avx2", "avx512f", "amx_bf16", "amx_tile")
    assert facts(bf16).bfloat16_isa == "AVX-512 BF16"
    assert facts(amx).bfloat16_isa == "AMX"
    assert not facts(("avx2", "avx512f", "avx512_vnni")).bfloat16_native
    assert not facts(bf16, ONEDNN_MAX_CPU_ISA="AVX2").bfloat16_native
    assert not facts(amx, DNNL_MAX_CPU_ISA="avx512_core_vnni").bfloat16_native  # old name
    assert facts(amx, ONEDNN_MAX_CPU_ISA="AVX512_CORE_BF16").bfloat16_isa == "AVX-512 BF16"
    assert facts(bf16, ONEDNN_MAX_CPU_ISA="no-such-isa").bfloat16_native  # oneDNN ignores it
    # ATen's and MKL's caps are recorded but leave oneDNN's bfloat16 alone
    assert facts(bf16, ATEN_CPU_CAPABILITY="avx2", MKL_ENABLE_INSTRUCTIONS="AVX2").bfloat16_native
    # the process's own environment, as a user sets it
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    assert not hardware.bfloat16_native() and not cpu_facts(SAPPHIRE).bfloat16_native
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA")
    assert cpu_facts(SAPPHIRE).bfloat16_native


@given(
    flags=st.sets(st.sampled_from(ISA_FLAGS)),
    cap=st.none() | st.sampled_from(sorted(ONEDNN_ISA_RANK)),
    case=st.sampled_from([str.upper, str.lower]),
)
def test_native_bfloat16_needs_a_bfloat16_isa_and_a_cap_at_or_above_it(flags, cap, case):
    env = {} if cap is None else {"ONEDNN_MAX_CPU_ISA": case(cap)}
    got = facts(tuple(flags), **env)
    has_isa = bool({"avx512_bf16", "amx_bf16"} & flags)
    rank = 99 if cap is None else ONEDNN_ISA_RANK[cap]
    assert got.bfloat16_native == (has_isa and rank >= ONEDNN_ISA_RANK["AVX512_CORE_BF16"])
    if rank <= ONEDNN_ISA_RANK["AVX2"]:
        assert not got.bfloat16_native and got.vector_isa != "AVX-512"
    # a cap only ever takes away
    assert got.bfloat16_native <= facts(tuple(flags)).bfloat16_native


@pytest.fixture
def host(monkeypatch):
    """Makes predictors built afterwards see a made-up CPU with ``flags``."""

    def use(*flags: str, **env: str) -> CpuFacts:
        made = facts(flags, **env)
        monkeypatch.setattr("scenesense_explore.predictor.predict.cpu_facts", lambda: made)
        return made

    return use


def test_a_tiny_predictor_reports_its_path_and_leaves_emulated_bfloat16_out(tiny_checkpoint, host):
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.frozen import FrozenDenoiser

    ckpt = tiny_checkpoint("bfloat16")
    host("avx2", "avx512f", "avx512_bf16")
    native = Predictor.load(ckpt, device="cpu")
    assert native.precision == "bfloat16"
    assert native.execution == "bfloat16 frozen graphs (AVX-512 BF16)"
    assert isinstance(native.denoiser(), FrozenDenoiser)

    host("avx2")  # an AVX2-only host: bfloat16 would be emulated
    slow = Predictor.load(ckpt, device="cpu")
    assert slow.precision == "float32" and slow.execution_of() == "eager"
    assert slow.execution == "float32 eager (AVX2; bfloat16 not native)"
    assert slow.denoiser() is slow.model
    local_map = np.full((40, 40, 23), -1, np.int8)
    local_map[:, :, 0] = 1
    assert (slow.predict(local_map, k=2, seed=0).vote[:, :, 0] == 1).all()
    # an explicit number format wins, in the constructor and in a call
    asked = Predictor.load(ckpt, device="cpu", precision="bfloat16")
    assert asked.precision == "bfloat16" and asked.execution.startswith("bfloat16 frozen graphs")
    assert "emulated" in asked.execution
    assert Predictor.load(ckpt, device="cpu", execution="frozen").execution.startswith(
        "float32 frozen graphs"
    )
    # a float32 checkpoint stays float32 on a bfloat16 host
    host("avx2", "avx512f", "amx_bf16", "amx_tile")
    fp32 = Predictor.load(tiny_checkpoint("float32"), device="cpu")
    assert fp32.execution == "float32 eager (AVX-512; AMX unused)"
    with pytest.raises(ValueError, match="execution"):
        Predictor.load(ckpt, device="cpu", execution="jit")


def test_a_float32_call_on_a_bfloat16_checkpoint_runs_without_autocast(
    tiny_checkpoint, host, monkeypatch
):
    from scenesense_explore.predictor import Predictor, sampling

    host("avx2", "avx512f", "avx512_bf16")
    predictor = Predictor.load(tiny_checkpoint("bfloat16"), device="cpu")
    seen = []
    real = sampling.autocast

    def spy(device: torch.device, precision: str):
        seen.append(precision)
        return real(device, precision)

    monkeypatch.setattr(sampling, "autocast", spy)
    local_map = np.full((40, 40, 23), -1, np.int8)
    predictor.predict(local_map, k=1, seed=0, precision="float32")
    assert seen and set(seen) == {"float32"}  # autocast disabled at every step


def test_onnx_runtime_denoiser_agrees_with_torch_float32(tiny_checkpoint):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.config import PredictorConfig
    from scenesense_explore.predictor.frozen import OnnxDenoiser

    predictor = Predictor.load(tiny_checkpoint("float32"), device="cpu")
    config: PredictorConfig = replace(predictor.config)
    onnx = OnnxDenoiser(predictor.model, threads=1)
    x = torch.randn(3, 23, 40, 40, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        want = predictor.model(x, torch.tensor(700))
    got = onnx(x, torch.tensor(700))
    assert got.shape == want.shape and float((got - want).abs().max()) < 1e-4
    assert onnx.graphs == 1 and onnx.config == config
    rng = np.random.default_rng(0)
    maps = rng.choice(np.array([-1, 0, 1], np.int8), size=(2, 40, 40, 23), p=[0.5, 0.4, 0.1])
    eager = predictor.predict(maps, k=2, seed=1)
    predictor._denoisers["float32"] = onnx
    through = predictor.predict(maps, k=2, seed=1)
    assert (eager.samples == through.samples).mean() > 0.999
