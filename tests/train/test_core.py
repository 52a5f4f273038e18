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
from pipelines.train.loss import class_weights, head_loss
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


def test_selection_best_epoch_and_patience() -> None:
    from pipelines.train.selection import best_index, should_stop

    def h(loss: float, ay: float, ap: float) -> dict[str, float]:
        return {"val_loss": loss, "val_acc_yaw": ay, "val_acc_pitch": ap}

    hist = [h(2.0, 0.2, 0.3), h(1.5, 0.4, 0.3), h(1.5, 0.5, 0.5), h(float("nan"), 0.5, 0.5)]
    hist = [{**r, "epoch": i} for i, r in enumerate(hist)]
    assert best_index(hist, "val_loss") == 1  # a tie keeps the earlier epoch; NaN never wins
    assert best_index(hist, "val_acc") == 2  # mean accuracy 0.5, first of the tie
    assert best_index(hist, "last") == 3
    assert should_stop(hist, "val_loss", 2) and not should_stop(hist, "val_loss", 3)
    assert should_stop(hist, "val_acc", 1) and not should_stop(hist, "val_acc", 2)
    assert not should_stop(hist, "val_loss", None) and not should_stop([], "val_loss", 1)
    with pytest.raises(ValueError):
        best_index([], "val_loss")
    with pytest.raises(ConfigError, match="optim"):
        preset("tiny", optim={"select": "last", "patience": 2})


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10 * math.log10(255**2 / mse)


def test_jpeg_size_and_reduced_decode() -> None:
    import cv2

    from pipelines.train.data import decode_image, jpeg_size

    rng = np.random.default_rng(0)
    for h, w, extra in (
        (480, 640, []),
        (490, 650, []),
        (37, 53, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
    ):
        img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        jpg = cv2.imencode(".jpg", img, extra)[1].tobytes()
        assert jpeg_size(jpg) == (h, w)
        assert decode_image(jpg, 96, 128).shape == (96, 128, 3)
    png = cv2.imencode(".png", np.zeros((10, 12, 3), np.uint8))[1].tobytes()
    assert jpeg_size(png) is None and decode_image(png, 5, 6).shape == (5, 6, 3)
    assert jpeg_size(b"\xff\xd8\xff") is None and jpeg_size(b"") is None
    # a 640x480 frame is decoded at 1/4 scale in the DCT domain: closer to a full decode +
    # anti-aliased INTER_AREA than a full decode + INTER_LINEAR (which aliases at 5x)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (0, 0), 2.0)
    jpg = cv2.imencode(".jpg", tex, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    full = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    ref = cv2.resize(full, (128, 96), interpolation=cv2.INTER_AREA)
    ours = decode_image(jpg, 96, 128)
    linear = cv2.resize(full, (128, 96), interpolation=cv2.INTER_LINEAR)
    assert _psnr(ours, ref) > 40 and _psnr(ours, ref) > _psnr(linear, ref) + 2
    reduced = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_REDUCED_COLOR_4)
    assert reduced.shape == (120, 160, 3)
    assert np.array_equal(ours, cv2.resize(reduced, (128, 96), interpolation=cv2.INTER_LINEAR))


def test_to_tensor_and_collate_match_torch() -> None:
    from torch.utils.data import default_collate

    from pipelines.train.data import collate, to_tensor

    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    ref = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float().div_(255.0)
    assert torch.equal(to_tensor(img), ref)
    items = [
        (to_tensor(rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)),
         torch.from_numpy(rng.normal(size=2).astype(np.float32)), torch.tensor(i), torch.tensor(6 - i))
        for i in range(5)
    ]  # fmt: skip
    for a, b in zip(collate(items), default_collate(items), strict=True):
        assert a.dtype == b.dtype and torch.equal(a, b)


def test_class_weights_balance_the_heads_classes() -> None:
    labels = np.r_[np.full(80, 3), np.full(15, 2), np.full(5, 4)]  # "straight on" dominates
    assert torch.equal(class_weights(labels, 7, 0.0), torch.ones(7))
    w = class_weights(labels, 7, 1.0).double()
    per_example = w[torch.from_numpy(labels)]
    assert float(per_example.mean()) == pytest.approx(1.0)
    totals = [float(per_example[torch.from_numpy(labels == c)].sum()) for c in (2, 3, 4)]
    assert totals == pytest.approx([totals[0]] * 3)  # every present class weighs the same
    assert float(w[0]) == pytest.approx(float(w.max()))  # absent: the largest weight
    half = class_weights(labels, 7, 0.5)
    assert float(half[3]) < 1.0 < float(half[2]) < float(half[4])
    logits = torch.randn(2, 100, 7, generator=torch.Generator().manual_seed(0))
    target = torch.from_numpy(labels).expand(2, -1)
    kw = {"label_smoothing": 0.1, "lambda_2": 0.1}
    plain = head_loss(logits, target, **kw)
    assert torch.allclose(head_loss(logits, target, weight=torch.ones(7), **kw), plain)
    weighted = head_loss(logits, target, weight=half, **kw)
    per = [float(head_loss(logits[:, i : i + 1], target[:, i : i + 1], **kw)) for i in range(100)]
    expect = np.mean(np.asarray(per) * half.numpy()[labels])
    assert float(weighted) == pytest.approx(expect, rel=1e-5)
