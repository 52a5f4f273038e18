"""Pure parts: Concrete Dropout, loss, metrics, model shapes, config, safe loading."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from pipelines.train.checkpoint import load_weights, save_weights
from pipelines.train.concrete_dropout import ConcreteDropout
from pipelines.train.config import ModelConfig, load_config, preset
from pipelines.train.errors import CheckpointError, ConfigError
from pipelines.train.loss import head_loss
from pipelines.train.metrics import confusion_matrix, expected_calibration_error
from pipelines.train.model import build_model


def test_ece_known_inputs() -> None:
    # bins of width 0.5: conf 0.3 -> bin 0, conf 0.9/0.8/0.6 -> bin 1
    probs = np.array([[0.3, 0.4, 0.3], [0.9, 0.05, 0.05], [0.8, 0.1, 0.1], [0.1, 0.6, 0.3]])
    labels = np.array([1, 0, 2, 1])
    # bin 0: one example, conf .4, correct -> |1 - .4| = .6; bin 1: conf (.9+.8+.6)/3,
    # acc 2/3 -> |2/3 - .7667| = .1
    exp = 0.25 * 0.6 + 0.75 * abs(2 / 3 - (0.9 + 0.8 + 0.6) / 3)
    assert expected_calibration_error(probs, labels, n_bins=2) == pytest.approx(exp)
    perfect = np.eye(3)[[0, 1, 2]]
    assert expected_calibration_error(perfect, np.array([0, 1, 2])) == 0.0


def test_confusion_matrix_counts() -> None:
    c = confusion_matrix(np.array([0, 1, 1, 6]), np.array([0, 1, 2, 6]))
    assert c.sum() == 4 and c[0, 0] == 1 and c[2, 1] == 1 and c[6, 6] == 1 and np.trace(c) == 3


def test_concrete_regulariser_matches_formula_and_p_is_learned() -> None:
    torch.manual_seed(0)
    cd = ConcreteDropout(torch.nn.Linear(5, 3), init_p=0.2, temperature=0.1)
    n, ls = 100, 0.1
    p = 0.2
    w2 = float(sum((w.detach() ** 2).sum() for w in cd.layer.parameters()))
    expect = ls**2 / n * w2 / (1 - p) + 2 * 5 / n * (p * math.log(p) + (1 - p) * math.log(1 - p))
    assert float(cd.regulariser(n_train=n, length_scale=ls).detach()) == pytest.approx(
        expect, rel=1e-5
    )
    opt = torch.optim.Adam(cd.parameters(), lr=0.05)
    x = torch.randn(64, 5)
    y = x @ torch.randn(5, 3)
    p0 = float(cd.p)
    for _ in range(30):
        loss = ((cd(x) - y) ** 2).mean() + cd.regulariser(n_train=n, length_scale=ls)
        opt.zero_grad()
        loss.backward()
        assert cd.p_logit.grad is not None and float(cd.p_logit.grad.abs()) > 0
        opt.step()
    assert abs(float(cd.p) - p0) > 1e-3


def test_concrete_dropout_mask_limits() -> None:
    cd = ConcreteDropout(torch.nn.Linear(4, 4, bias=False), init_p=0.5, temperature=1e-3)
    torch.nn.init.eye_(cd.layer.weight)
    x = torch.ones(1, 4)
    # u -> 0: keep everything (scaled 1/(1-p)); u -> 1: drop everything
    assert torch.allclose(cd(x, torch.full((1, 4), 1e-6)), torch.full((1, 4), 2.0), atol=1e-3)
    assert torch.allclose(cd(x, torch.full((1, 4), 1 - 1e-6)), torch.zeros(1, 4), atol=1e-3)


@given(
    st.lists(st.floats(-5, 5), min_size=7, max_size=7),
    st.integers(0, 6),
    st.floats(0, 0.5),
)
def test_head_loss_matches_paper(logits: list[float], label: int, eps: float) -> None:
    z = torch.tensor([logits], dtype=torch.float64)
    f = torch.softmax(z, -1)[0].numpy()
    q = np.full(7, eps / 7)
    q[label] += 1 - eps
    for lam in (0.0, 0.3):
        expect = -(q * np.log(f)).sum() + lam * (f * np.log(f)).sum()
        got = float(head_loss(z, torch.tensor([label]), label_smoothing=eps, lambda_2=lam))
        assert got == pytest.approx(expect, rel=1e-9, abs=1e-9)
    # the confidence penalty costs a peaked prediction more than a flat one
    flat = torch.zeros(1, 7, dtype=torch.float64)
    peaked = flat.clone()
    peaked[0, label] = 8.0
    kw = {"label_smoothing": 0.0, "lambda_2": 1.0}

    def pen(t):
        return float(head_loss(t, torch.tensor([label]), **kw)) - float(
            head_loss(t, torch.tensor([label]), label_smoothing=0.0, lambda_2=0.0)
        )  # noqa: E731

    assert pen(flat) < pen(peaked)


@pytest.mark.parametrize("combine", ["multiply", "concat"])
@pytest.mark.parametrize("fmt", ["cartesian", "polar"])
def test_model_shapes_and_shared_backbone(combine: str, fmt: str) -> None:
    torch.set_num_threads(1)
    m = build_model(
        ModelConfig(kind="gc", width=4, hidden=8, goal_combine=combine, goal_format=fmt), 0
    ).eval()  # type: ignore[arg-type]
    x, g = torch.rand(3, 3, 32, 48), torch.randn(3, 2)
    noise = m.draw_noise(3, 5, torch.Generator().manual_seed(0))
    y, p = m(x, g, noise, n_samples=5)
    assert y.shape == p.shape == (5, 3, 7)
    # samples over one backbone pass equal separate passes with the same noise
    z = m.features(x, g)
    y2, _ = m.heads(z, 5, noise)
    assert torch.equal(y, y2)
    # different goals change the output; the samples differ from each other (dropout on)
    y3, _ = m(x, -g, noise, n_samples=5)
    assert not torch.allclose(y, y3)
    assert not torch.allclose(y[0], y[1])


def test_weights_reproducible_from_seed() -> None:
    a = build_model(ModelConfig(width=4, hidden=8), 5).state_dict()
    b = build_model(ModelConfig(width=4, hidden=8), 5).state_dict()
    c = build_model(ModelConfig(width=4, hidden=8), 6).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


class _Evil:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (Path.touch, (Path(self.marker),))  # type: ignore[return-value]


def test_safe_loading_refuses_pickles(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    evil = tmp_path / "model.safetensors"
    torch.save({"w": torch.zeros(1), "x": _Evil(str(marker))}, evil)
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        load_weights(evil)
    raw = tmp_path / "raw.pkl"
    raw.write_bytes(pickle.dumps(_Evil(str(marker))))
    with pytest.raises(CheckpointError):
        load_weights(raw)
    assert not marker.exists()
    # and a real weights file round-trips
    good = tmp_path / "good.safetensors"
    save_weights(good, {"a": torch.arange(3.0)}, {"k": 1})
    t, meta = load_weights(good)
    assert torch.equal(t["a"], torch.arange(3.0)) and meta == {"k": 1}


def test_config_toml_overrides_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text('preset = "tiny"\nseed = 4\n[model]\nkind = "gc"\ngoal_combine = "concat"\n')
    c = load_config(f)
    assert c.preset == "tiny" and c.seed == 4 and c.model.kind == "gc"
    assert c.model.width == preset("tiny").model.width
    f.write_text("[optim]\nbatch_size = 0\n")
    with pytest.raises(ConfigError, match="optim.batch_size"):
        load_config(f)
    f.write_text("[model]\nkidn = 'gc'\n")
    with pytest.raises(ConfigError, match="model.kidn"):
        load_config(f)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("huge")
