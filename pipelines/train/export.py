"""Export a trained policy for the robot's Jetson: TorchScript (dropout sampled inside) and
ONNX (dropout noise as explicit inputs), each checked against the eager model."""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from pipelines.train.errors import TrainError
from pipelines.train.model import PolicyNet

__all__ = ["MCPolicyModule", "ExportReport", "export_torchscript", "export_onnx", "export_run"]


class MCPolicyModule(nn.Module):
    """image (1, 3, H, W) float BGR [0, 1], goal (1, 2) metres -> mean yaw and pitch
    probabilities (1, 7) over ``n_samples`` dropout samples (one backbone pass).

    ``noise`` given: the dropout noise tensors (the ONNX form); else drawn with torch.rand.
    """

    def __init__(self, model: PolicyNet, n_samples: int) -> None:
        super().__init__()
        self.model = model
        self.n_samples = n_samples
        self.eval()

    def forward(
        self, image: Tensor, goal: Tensor, u0: Tensor | None = None, u1: Tensor | None = None,
        u2: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:  # fmt: skip
        z = self.model.features(image, goal if self.model.kind == "gc" else None)
        noise = None if u0 is None or u1 is None or u2 is None else [u0, u1, u2]
        yl, pl_ = self.model.heads(z, self.n_samples, noise)
        return torch.softmax(yl, -1).mean(0), torch.softmax(pl_, -1).mean(0)


@dataclass(frozen=True)
class ExportReport:
    path: Path
    max_abs_diff: float
    checked: str


def _inputs(model: PolicyNet, h: int, w: int) -> tuple[Tensor, Tensor]:
    g = torch.Generator().manual_seed(0)
    return torch.rand(1, 3, h, w, generator=g), torch.tensor([[2.0, -1.0]])


def export_torchscript(
    model: PolicyNet, path: str | Path, *, image_height: int, image_width: int, n_samples: int
) -> ExportReport:
    """Trace to TorchScript, reload it, and compare with eager under the same RNG seed."""
    mod = MCPolicyModule(model, n_samples)
    x, g = _inputs(model, image_height, image_width)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(mod, (x, g), check_trace=False)  # type: ignore[no-untyped-call]
        traced.save(str(path))
        loaded = torch.jit.load(str(path))  # type: ignore[no-untyped-call]
        torch.manual_seed(123)
        ey, ep = mod(x, g)
        torch.manual_seed(123)
        ty, tp = loaded(x, g)
    diff = float(max((ey - ty).abs().max(), (ep - tp).abs().max()))
    if diff > 1e-5:
        raise TrainError(f"{path}: TorchScript output differs from eager by {diff:.2e}")
    return ExportReport(Path(path), diff, "torch.jit.load, same RNG seed as eager")


def export_onnx(
    model: PolicyNet, path: str | Path, *, image_height: int, image_width: int, n_samples: int
) -> ExportReport:
    """Export to ONNX with the noise as inputs, check with ``onnx.checker`` and, where onnx's
    reference evaluator runs the graph, compare its outputs with eager."""
    import onnx

    mod = MCPolicyModule(model, n_samples)
    x, g = _inputs(model, image_height, image_width)
    noise = model.draw_noise(1, n_samples, torch.Generator().manual_seed(1))
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            mod, (x, g, *noise), buf,  # type: ignore[arg-type]
            dynamo=False, opset_version=17,
            input_names=["image", "goal", "u0", "u1", "u2"], output_names=["yaw", "pitch"],
        )  # fmt: skip
        mod.eval()  # the exporter restores the module's mode; compare in eval (BN running stats)
        ey, ep = mod(x, g, *noise)
    proto = onnx.load_from_string(buf.getvalue())
    onnx.checker.check_model(proto, full_check=True)
    Path(path).write_bytes(buf.getvalue())
    try:
        from onnx.reference import ReferenceEvaluator

        feeds = {"image": x.numpy(), "goal": g.numpy()}
        feeds.update({f"u{i}": u.numpy() for i, u in enumerate(noise)})
        names = {i.name for i in proto.graph.input}
        oy, op = ReferenceEvaluator(proto).run(None, {k: v for k, v in feeds.items() if k in names})
    except Exception as e:  # the reference evaluator lacks some ops in some onnx versions
        return ExportReport(Path(path), float("nan"), f"onnx.checker only ({type(e).__name__})")
    diff = float(max(abs(oy - ey.numpy()).max(), abs(op - ep.numpy()).max()))
    if diff > 1e-4:
        raise TrainError(f"{path}: ONNX reference output differs from eager by {diff:.2e}")
    return ExportReport(Path(path), diff, "onnx.checker + onnx.reference evaluator")


def export_run(run_dir: str | Path, *, onnx: bool = True) -> list[ExportReport]:
    """Export a run's policy as ``policy.ts`` (TorchScript) and ``policy.onnx`` in its folder."""
    from pipelines.train.run import load_model

    rd = Path(run_dir)
    model, cfg = load_model(rd)
    kw = {
        "image_height": cfg.data.image_height,
        "image_width": cfg.data.image_width,
        "n_samples": cfg.eval.mc_samples,
    }
    out = [export_torchscript(model, rd / "policy.ts", **kw)]
    if onnx:
        out.append(export_onnx(model, rd / "policy.onnx", **kw))
    return out
