"""A CPU inference copy of the denoiser that runs frozen TorchScript graphs.

Freezing folds the weights into the graph as constants, and ``optimize_for_inference`` then
prepacks the convolutions' weights for oneDNN and fuses their adds, so a step no longer reorders
every weight (``benchmarks/predictor.py``: the shipped bfloat16 step about 14 % faster on this
2-core CPU). ``torch.compile`` gives a little more but takes a minute to build; a graph here takes
about 1.5 s, once per input shape. TorchScript is deprecated in favour of ``torch.compile`` but is
what the pinned torch does quickly; its deprecation warnings are silenced around the build only.
"""

from __future__ import annotations

import copy
import io
import warnings
from collections import OrderedDict
from typing import Any

import torch
from torch import nn

from scenesense_explore.predictor.model import OccupancyDenoiser

MAX_GRAPHS = 4  # input shapes kept (the planner's calls of 1-3 windows and one more)


class _Call(nn.Module):
    """The denoiser's forward with only the inputs one signature passes (tracing takes no None)."""

    def __init__(self, denoiser: OccupancyDenoiser, has_tokens: bool, has_map: bool) -> None:
        super().__init__()
        self.denoiser = denoiser
        self.has_tokens, self.has_map = has_tokens, has_map

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, *extra: torch.Tensor):
        rest = list(extra)
        tokens = rest.pop(0) if self.has_tokens else None
        map_channels = rest.pop(0) if self.has_map else None
        return self.denoiser(sample, timestep, tokens, map_channels=map_channels)


class _GraphPerSignature(nn.Module):
    """A drop-in for ``denoiser``'s inference that runs a graph built per input signature on
    first use and keeps the ``MAX_GRAPHS`` used last; subclasses say how a graph is built."""

    def __init__(self, denoiser: OccupancyDenoiser) -> None:
        super().__init__()
        self.denoiser = denoiser
        self.config = denoiser.config
        self._graphs: OrderedDict[tuple, Any] = OrderedDict()

    def map_channels(self, observed: torch.Tensor) -> torch.Tensor:
        return self.denoiser.map_channels(observed)

    def null_tokens(self, batch: int, length: int = 1) -> torch.Tensor:
        return self.denoiser.null_tokens(batch, length)

    @property
    def graphs(self) -> int:
        """How many input signatures have a graph now."""
        return len(self._graphs)

    def _graph_for(self, key: tuple, inputs: list[torch.Tensor], has_tokens: bool, has_map: bool):
        """The graph of this signature, built now if it has none."""
        graph = self._graphs.get(key)
        if graph is None:
            graph = self._build(inputs, has_tokens, has_map)
            self._graphs[key] = graph
            if len(self._graphs) > MAX_GRAPHS:
                self._graphs.popitem(last=False)
        else:
            self._graphs.move_to_end(key)
        return graph

    def _build(self, inputs: list[torch.Tensor], has_tokens: bool, has_map: bool) -> Any:
        raise NotImplementedError


class FrozenDenoiser(_GraphPerSignature):
    """``denoiser``'s inference, through a frozen graph per input signature (shape, dtype and
    which inputs are given), built on first use. The weights are frozen into each graph when
    it is built: change them before predicting, not after. Inference only (no gradients)."""

    def __init__(self, denoiser: OccupancyDenoiser) -> None:
        super().__init__(denoiser.eval())

    def forward(
        self,
        sample: torch.Tensor,
        timestep: torch.Tensor,
        tokens: torch.Tensor | None = None,
        map_channels: torch.Tensor | None = None,
    ) -> torch.Tensor:
        timestep = torch.as_tensor(timestep, device=sample.device)
        inputs = [t for t in (sample, timestep, tokens, map_channels) if t is not None]
        key = (
            tokens is not None,
            map_channels is not None,
            *((tuple(t.shape), t.dtype) for t in inputs),
        )
        graph = self._graph_for(key, inputs, tokens is not None, map_channels is not None)
        with torch.inference_mode():
            return graph(*inputs)

    def _build(
        self, inputs: list[torch.Tensor], has_tokens: bool, has_map: bool
    ) -> torch.jit.ScriptModule:
        """Trace, freeze and optimise the forward for these inputs' signature."""
        call = _Call(self.denoiser, has_tokens, has_map).eval()
        with warnings.catch_warnings(), torch.inference_mode():
            # the tracer's notes on Python branches (the shape is fixed per graph) and
            # TorchScript's deprecation notices
            warnings.simplefilter("ignore")
            traced = torch.jit.trace(call, tuple(inputs), check_trace=False)
            return torch.jit.optimize_for_inference(torch.jit.freeze(traced))


class OnnxDenoiser(_GraphPerSignature):
    """``denoiser``'s float32 inference through ONNX Runtime (CPUExecutionProvider), one
    exported graph and session per input signature, built on first use (about 2 s each).

    Measured beside the frozen graphs by ``benchmarks/predictor.py --compare-paths``; the
    predictor does not pick it: on a 2-core AVX-512 host the shipped model's 4-window call
    took 0.77 s through it against 0.66 s in eager float32 torch (same votes). ONNX
    Runtime picks its kernels from the CPU alone: ``ONEDNN_MAX_CPU_ISA``,
    ``MKL_ENABLE_INSTRUCTIONS`` and ``ATEN_CPU_CAPABILITY`` do not restrict it. Needs the
    ``onnx`` extra (onnxruntime and onnx). ``threads``: intra-op threads (default: torch's).
    """

    def __init__(self, denoiser: OccupancyDenoiser, threads: int | None = None) -> None:
        import onnxruntime  # the optional extra, imported only when this path is asked for

        # a float32 copy in NCHW, so that what is exported is the float32 network
        copied = copy.deepcopy(denoiser).float().to(memory_format=torch.contiguous_format)
        super().__init__(copied.eval().requires_grad_(False))
        self._ort = onnxruntime
        self.threads = threads or torch.get_num_threads()

    def forward(
        self,
        sample: torch.Tensor,
        timestep: torch.Tensor,
        tokens: torch.Tensor | None = None,
        map_channels: torch.Tensor | None = None,
    ) -> torch.Tensor:
        timestep = torch.as_tensor(timestep, dtype=torch.int64)
        inputs = [
            t.float().contiguous() if t.is_floating_point() else t.contiguous()
            for t in (sample, timestep, tokens, map_channels)
            if t is not None
        ]
        key = (tokens is not None, map_channels is not None, *(tuple(t.shape) for t in inputs))
        session = self._graph_for(key, inputs, tokens is not None, map_channels is not None)
        names = [i.name for i in session.get_inputs()]
        feed = {n: t.numpy() for n, t in zip(names, inputs, strict=True)}
        return torch.from_numpy(session.run(None, feed)[0])

    def _build(self, inputs: list[torch.Tensor], has_tokens: bool, has_map: bool) -> Any:
        """Export the forward for these inputs' signature and open a session on it."""
        call = _Call(self.denoiser, has_tokens, has_map).eval()
        names = ["sample", "timestep"] + ["tokens"] * has_tokens + ["map_channels"] * has_map
        buffer = io.BytesIO()
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")  # the tracer's notes, as for the frozen graphs
            torch.onnx.export(
                call,
                tuple(inputs),
                buffer,
                input_names=names,
                output_names=["noise"],
                opset_version=17,
                dynamo=False,
            )
        options = self._ort.SessionOptions()
        options.intra_op_num_threads = self.threads
        options.inter_op_num_threads = 1
        options.graph_optimization_level = self._ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        return self._ort.InferenceSession(
            buffer.getvalue(), options, providers=["CPUExecutionProvider"]
        )
