"""Sliding-window OGD (eq. 13-14, Algorithm 2): orthogonality, window, SGD limit, eq. 19, resume."""

from __future__ import annotations

import io
import itertools

import pytest
import torch
from torch import nn

from nsrl.optim import FlatAdam, SlidingWindowOGD


def _mlp(seed: int = 0, dtype: torch.dtype = torch.float32) -> nn.Module:
    """212 parameters over four tensors of different shapes."""
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(8, 16), nn.Tanh(), nn.Linear(16, 4)).to(dtype)


def _backward(model: nn.Module, opt: torch.optim.Optimizer, gen: torch.Generator) -> None:
    """A fresh random loss each call (random inputs and output weights), so gradients vary."""
    x = torch.randn(32, 8, generator=gen)
    w = torch.randn(32, 4, generator=gen)
    opt.zero_grad()
    (model(x) * w).mean().backward()


def _flat_grad(model: nn.Module) -> torch.Tensor:
    return torch.cat([p.grad.reshape(-1) for p in model.parameters()]).to(torch.float64)


def _flat_params(model: nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()]).clone()


def _cos(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = a.to(torch.float64), b.to(torch.float64)
    return (a @ b) / (a.norm() * b.norm())


def test_applied_direction_orthogonal_to_window() -> None:
    model = _mlp()
    opt = SlidingWindowOGD(model.parameters(), window=5, lr=0.05)
    gen = torch.Generator().manual_seed(1)
    worst = 0.0
    for t in range(50):
        _backward(model, opt, gen)
        window = opt.directions()
        before = _flat_params(model)
        opt.step()
        applied = _flat_grad(model)  # .grad holds the projected gradient after step
        # The parameters moved by -lr * lambda (float32 rounding aside).
        torch.testing.assert_close(_flat_params(model) - before, (-0.05 * applied).float(), rtol=0, atol=1e-6)
        assert window.shape[0] == min(t, 5)
        for d in window:
            worst = max(worst, abs(float(_cos(applied, d))))
        # the enqueued direction is the applied one
        assert float(_cos(opt.directions()[-1], applied)) > 1 - 1e-12
    assert worst < 1e-6
    # The window itself stays mutually orthogonal (the induction in the module docstring).
    w = opt.directions()
    gram = (w / w.norm(dim=1, keepdim=True)) @ (w / w.norm(dim=1, keepdim=True)).T
    torch.testing.assert_close(gram, torch.eye(5, dtype=torch.float64), rtol=0, atol=1e-10)


@pytest.mark.parametrize("reorth", ["never", "auto", "always", "gram"])
def test_low_rank_gradient_stream_needs_second_pass(reorth: str) -> None:
    """Gradients in a fixed 5-d subspace (plus noise) with window 5: most of each gradient is
    projected away, one-pass Gram-Schmidt errors compound geometrically even in float64, and the
    second ("twice is enough") pass keeps the applied directions orthogonal to the window."""
    gen = torch.Generator().manual_seed(11)
    basis = torch.randn(5, 500, generator=gen)
    p = nn.Parameter(torch.zeros(500))
    opt = SlidingWindowOGD([p], window=5, lr=0.1, reorth=reorth)  # type: ignore[arg-type]
    worst = 0.0
    for _ in range(150):
        window = opt.directions()
        opt.zero_grad()
        p.grad.copy_(torch.randn(5, generator=gen) @ basis + 1e-3 * torch.randn(500, generator=gen))
        opt.step()
        for d in window:
            worst = max(worst, abs(float(_cos(p.grad, d))))
    if reorth == "never":
        assert worst > 1e-3  # the literal one-pass formula drifts: the reason for the second pass
    else:
        assert worst < 1e-6


def test_gram_projection_is_eq13() -> None:
    """The default ``reorth="gram"`` applies eq. 13 as written (the window being orthogonal)."""
    gen = torch.Generator().manual_seed(5)
    p = nn.Parameter(torch.zeros(400, dtype=torch.float64))
    opt = SlidingWindowOGD([p], window=4, lr=0.1)
    for _ in range(30):
        window = opt.directions()
        g = torch.randn(400, generator=gen, dtype=torch.float64) + 2.0  # correlated gradients
        expected = g - sum(((g @ d) / (d @ d)) * d for d in window) if len(window) else g
        opt.zero_grad()
        p.grad.copy_(g)
        opt.step()
        torch.testing.assert_close(p.grad, expected, rtol=0, atol=1e-10)


def test_not_orthogonal_beyond_window() -> None:
    p = nn.Parameter(torch.zeros(300))
    opt = SlidingWindowOGD([p], window=1, lr=0.1)
    gen = torch.Generator().manual_seed(0)
    common = torch.randn(300, generator=gen)
    applied = []
    for _ in range(8):
        opt.zero_grad()
        p.grad.copy_(common + 0.5 * torch.randn(300, generator=gen))
        opt.step()
        applied.append(p.grad.clone())
    for t in range(2, 8):
        assert abs(float(_cos(applied[t], applied[t - 1]))) < 1e-6  # inside the window
        assert abs(float(_cos(applied[t], applied[t - 2]))) > 0.2  # two steps back: free


def test_window_never_exceeds_n() -> None:
    model = _mlp()
    opt = SlidingWindowOGD(model.parameters(), window=3, lr=0.01)
    gen = torch.Generator().manual_seed(2)
    counts = []
    for _ in range(12):
        _backward(model, opt, gen)
        opt.step()
        counts.append(opt.window_count)
        assert opt.directions().shape == (opt.window_count, 212)
    assert counts == [1, 2, 3] + [3] * 9
    assert int(opt.last_stats["window"]) == 3


def test_window_zero_is_sgd_exactly() -> None:
    a, b = _mlp(3), _mlp(3)
    ogd = SlidingWindowOGD(a.parameters(), window=0, lr=0.1)
    sgd = torch.optim.SGD(b.parameters(), lr=0.1)
    ga, gb = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    for _ in range(10):
        _backward(a, ogd, ga)
        _backward(b, sgd, gb)
        ogd.step()
        sgd.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_base_sgd_matches_plain_mode() -> None:
    """base mode feeds lambda to the wrapped optimizer: with SGD that is the plain update."""
    a, b = _mlp(5), _mlp(5)
    plain = SlidingWindowOGD(a.parameters(), window=4, lr=0.1)
    based = SlidingWindowOGD(b.parameters(), window=4, lr=0.1, base=torch.optim.SGD)
    ga, gb = torch.Generator().manual_seed(6), torch.Generator().manual_seed(6)
    for _ in range(10):
        _backward(a, plain, ga)
        _backward(b, based, gb)
        plain.step()
        based.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_convex_quadratic_loss_decreases_every_step() -> None:
    """Eq. 19: for alpha < 2/L the loss strictly decreases while lambda != 0."""
    gen = torch.Generator().manual_seed(7)
    q, _ = torch.linalg.qr(torch.randn(20, 20, generator=gen, dtype=torch.float64))
    eig = torch.linspace(0.1, 5.0, 20, dtype=torch.float64)
    a_mat = q @ torch.diag(eig) @ q.T
    w1 = nn.Parameter(torch.randn(4, 3, generator=gen, dtype=torch.float64))
    w2 = nn.Parameter(torch.randn(8, generator=gen, dtype=torch.float64))
    opt = SlidingWindowOGD([w1, w2], window=5, lr=1.9 / float(eig.max()))

    def loss() -> torch.Tensor:
        theta = torch.cat([w1.reshape(-1), w2])
        return 0.5 * theta @ a_mat @ theta

    losses = []
    for _ in range(60):
        opt.zero_grad()
        value = loss()
        value.backward()
        losses.append(float(value.detach()))
        opt.step()
        assert not bool(opt.last_stats["skipped"])
    losses.append(float(loss().detach()))
    assert all(b < a for a, b in itertools.pairwise(losses))
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.parametrize("base", [None, torch.optim.Adam, FlatAdam])
def test_state_dict_round_trip(base: type[torch.optim.Optimizer] | None) -> None:
    kw = {"window": 3, "lr": 0.01, "base": base}
    a = _mlp(8)
    opt_a = SlidingWindowOGD(a.parameters(), **kw)
    gen = torch.Generator().manual_seed(9)
    for _ in range(5):  # past the window size: the ring pointer has wrapped
        _backward(a, opt_a, gen)
        opt_a.step()
    buf = io.BytesIO()
    torch.save(opt_a.state_dict(), buf)
    buf.seek(0)

    b = _mlp(99)
    b.load_state_dict(a.state_dict())
    opt_b = SlidingWindowOGD(b.parameters(), **kw)
    opt_b.load_state_dict(torch.load(buf, weights_only=False))
    assert torch.equal(opt_a.directions(), opt_b.directions())

    gen_b = torch.Generator()
    gen_b.set_state(gen.get_state())
    for _ in range(6):
        _backward(a, opt_a, gen)
        _backward(b, opt_b, gen_b)
        opt_a.step()
        opt_b.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert torch.equal(opt_a.directions(), opt_b.directions())


def test_near_zero_direction_is_skipped() -> None:
    model = _mlp()
    opt = SlidingWindowOGD(model.parameters(), window=2, lr=0.1)
    opt.zero_grad()
    model(torch.randn(16, 8)).sum().backward()
    g = opt.flat.grad.clone()
    opt.step()
    # The same gradient again: lambda_2 = g - proj(g, lambda_1 = g) ~ 0.
    opt.flat.grad.copy_(g)
    before = _flat_params(model)
    opt.step()
    stats = opt.last_stats
    assert bool(stats["skipped"])
    assert opt.window_count == 1
    assert float(stats["proj_norm"]) < 1e-6 * float(stats["grad_norm"])
    assert float(stats["removed_frac"]) == 1.0
    assert torch.equal(_flat_params(model), before)  # a zero direction was applied
    assert all(torch.isfinite(p).all() for p in model.parameters())
    # zero gradient: skipped too, no division by zero
    opt.zero_grad()
    opt.step()
    assert bool(opt.last_stats["skipped"]) and opt.window_count == 1
    assert torch.isfinite(opt.directions()).all()
    assert float(opt.last_stats["removed_frac"]) == 0.0


def test_stats_and_views_over_several_tensors() -> None:
    model = _mlp()
    opt = SlidingWindowOGD(model.parameters(), window=4, lr=0.05, base=FlatAdam)
    shapes = [tuple(p.shape) for p in model.parameters()]
    assert len(set(shapes)) == 4
    gen = torch.Generator().manual_seed(10)
    _backward(model, opt, gen)
    opt.step()
    assert float(opt.last_stats["removed_frac"]) == 0.0  # empty window: nothing removed
    for _ in range(5):
        _backward(model, opt, gen)
        g = _flat_grad(model)
        opt.step()
        stats = opt.last_stats
        assert 0.0 < float(stats["removed_frac"]) < 1.0
        assert float(opt.removed_frac()) == float(stats["removed_frac"])  # what the agents log
        assert float(stats["grad_norm"]) == pytest.approx(float(g.norm()), rel=1e-12)
        kept = float(_flat_grad(model).norm() / g.norm())
        assert float(stats["kept_frac"]) == pytest.approx(kept, rel=1e-5)
    # FlatAdam's FlatParams was adopted: parameters and grads still view one shared buffer.
    assert opt.flat is opt.base.flat
    opt._check_views()
    opt.zero_grad()
    assert all(p.grad is not None and not p.grad.any() for p in model.parameters())


@pytest.mark.parametrize("reorth", ["gram", "auto"])
def test_float32_window_keeps_applied_directions_orthogonal(reorth: str) -> None:
    """The float32 window (``ogd.dtype``) on the hard stream above, where the projection removes
    ~99.9% of each gradient: one float32 pass leaves |cos| ~5e-5, so a second pass is taken
    ("gram": only there; "auto": DGKS) and every applied direction stays within |cos| < 1e-5."""
    gen = torch.Generator().manual_seed(11)
    basis = torch.randn(5, 500, generator=gen)
    p = nn.Parameter(torch.zeros(500))
    opt = SlidingWindowOGD([p], window=5, lr=0.1, reorth=reorth, dtype=torch.float32)  # type: ignore[arg-type]
    assert opt.directions().dtype == torch.float32
    worst, passes = 0.0, 0
    for _ in range(150):
        window = opt.directions()
        opt.zero_grad()
        p.grad.copy_(torch.randn(5, generator=gen) @ basis + 1e-3 * torch.randn(500, generator=gen))
        opt.step()
        passes = max(passes, opt._last_passes)
        for d in window:
            worst = max(worst, abs(float(_cos(p.grad, d))))
    assert 0 < worst < 1e-5 and passes == 2


def test_float32_window_on_an_mlp_stream_needs_one_pass() -> None:
    model = _mlp()
    opt = SlidingWindowOGD(model.parameters(), window=5, lr=0.05, dtype=torch.float32)
    gen = torch.Generator().manual_seed(1)
    worst, passes = 0.0, 0
    for _ in range(50):
        _backward(model, opt, gen)
        window = opt.directions()
        opt.step()
        passes = max(passes, opt._last_passes)
        for d in window:
            worst = max(worst, abs(float(_cos(_flat_grad(model), d))))
    assert worst < 1e-5 and passes == 1


def test_float32_window_loads_a_float64_state() -> None:
    gen = torch.Generator().manual_seed(3)
    p64, p32 = nn.Parameter(torch.zeros(50)), nn.Parameter(torch.zeros(50))
    a = SlidingWindowOGD([p64], window=3, lr=0.1)
    for _ in range(4):
        p64.grad.copy_(torch.randn(50, generator=gen))
        a.step()
    b = SlidingWindowOGD([p32], window=3, lr=0.1, dtype=torch.float32)
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(b.directions(), a.directions().float())
    with pytest.raises(ValueError, match="dtype must be"):
        SlidingWindowOGD([nn.Parameter(torch.zeros(3))], dtype=torch.float16)


def test_ogd_dtype_setting_and_runs_saved_before_it() -> None:
    from nsrl.agents.tde_ogd import OGDConfig, ogd_optimizer
    from nsrl.errors import UsageError
    from nsrl.experiments.config import fill_added_keys

    with pytest.raises(UsageError, match=r"ogd\.dtype must be float32"):
        OGDConfig(dtype="float16")
    opt = ogd_optimizer(OGDConfig())(nn.Linear(3, 2).parameters(), 1e-3)
    assert opt.directions().dtype == torch.float32
    assert fill_added_keys({"ogd": {"window": 10}})["ogd"]["dtype"] == "float64"
