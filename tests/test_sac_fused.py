"""The fused SAC update (hand-written backward passes) against autograd, and its settings."""

from __future__ import annotations

import pytest
import torch

from nsrl import hardware
from nsrl.agents import sac_fused
from nsrl.agents.buffers import Batch
from nsrl.agents.networks import EnsembleMLP
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.agents.sac_fused import MLPPass
from nsrl.errors import UsageError
from nsrl.experiments.config import RunConfig, dump_config, load_config
from nsrl.nn import mlp
from nsrl.optim.flat import FlatAdam


def batches(obs: int, act: int, n: int, b: int = 64) -> list[Batch]:
    g = torch.Generator().manual_seed(1)
    return [Batch(torch.randn(b, obs, generator=g), torch.rand(b, act, generator=g) * 2 - 1,
                  torch.randn(b, generator=g), torch.randn(b, obs, generator=g),
                  (torch.rand(b, generator=g) < 0.2).float()) for _ in range(n)]


def trained(n_updates: int, **kw) -> tuple[SACLearner, torch.Tensor]:
    torch.manual_seed(0)
    learner = SACLearner(5, 2, SACConfig(hidden_sizes=[32, 32], **kw))
    torch.manual_seed(7)
    stats = torch.stack([learner.update(b) for b in batches(5, 2, n_updates)])
    return learner, stats


def flat(learner: SACLearner) -> torch.Tensor:
    nets = [learner.actor, learner.critic, learner.critic_target]
    return torch.cat([p.detach().reshape(-1) for m in nets for p in m.parameters()]
                     + [learner.log_alpha.detach().reshape(1)])


def test_fused_update_follows_autograd():
    ref, ref_stats = trained(4, update="autograd")
    fused, stats = trained(4, update="fused", matmul="fp32")
    assert isinstance(fused._step, sac_fused.FusedSACUpdate)
    torch.testing.assert_close(flat(fused), flat(ref), rtol=0, atol=1e-6)
    torch.testing.assert_close(stats, ref_stats, rtol=1e-5, atol=1e-5)
    # The optimizer state moved the same way too.
    for a, b in ((fused.critic_opt, ref.critic_opt), (fused.actor_opt, ref.actor_opt)):
        sa, sb = a.state_dict()["state"][0], b.state_dict()["state"][0]
        torch.testing.assert_close(sa["exp_avg"], sb["exp_avg"], rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("ensemble", [False, True])
def test_mlp_pass_gradients_match_autograd(ensemble):
    torch.manual_seed(0)
    net = EnsembleMLP(2, 6, 3, [16, 16]) if ensemble else mlp(6, 3, [16, 16])
    x = torch.randn(10, 6, requires_grad=True)
    g_out = torch.randn(2, 10, 3) if ensemble else torch.randn(10, 3)
    (net(x) * g_out).sum().backward()
    want = [p.grad.clone() for p in net.parameters()]
    want_x = x.grad.clone()
    for p in net.parameters():
        p.grad = torch.full_like(p, 5.0)  # the pass overwrites, never accumulates
    p_ = MLPPass(net, bf16=False)
    with torch.no_grad():
        out = p_.forward(x.detach(), save=True)
        torch.testing.assert_close(out, net(x))
        got_x = p_.backward(g_out, input_grad=True)
    for p, w in zip(net.parameters(), want, strict=True):
        torch.testing.assert_close(p.grad, w, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(got_x, want_x, rtol=1e-5, atol=1e-6)


def test_mlp_pass_input_grad_only_leaves_weight_grads():
    torch.manual_seed(0)
    net = EnsembleMLP(2, 4, 1, [8])
    for p in net.parameters():
        p.grad = torch.zeros_like(p)
    p_ = MLPPass(net, bf16=False)
    with torch.no_grad():
        p_.forward(torch.randn(5, 4), save=True)
        g = p_.backward(torch.ones(2, 5, 1), weight_grads=False, input_grad=True)
    assert g is not None and g.shape == (5, 4)
    assert all(bool((p.grad == 0).all()) for p in net.parameters())


def test_mlp_pass_bf16_only_inner_layers():
    assert MLPPass(mlp(3, 2, [8, 8, 8]), bf16=True).low == [False, True, True, False]
    assert MLPPass(mlp(3, 2, [8]), bf16=True).low == [False, False]
    assert MLPPass(mlp(3, 2, [8, 8]), bf16=False).low == [False, False, False]
    with pytest.raises(TypeError, match="MLPPass takes"):
        MLPPass(torch.nn.Linear(2, 2), bf16=False)


def test_bf16_request_runs_exactly_where_the_probe_says():
    """On every CPU: where ``hardware.bf16_matmuls_run()`` says yes, the bf16 update really ran
    (weights differ from fp32) and stays close; where it says no, the request is a no-op there
    (the same weights bit for bit), which is why nsrl refuses to train with a forced bf16."""
    before = torch.backends.mkldnn.matmul.fp32_precision
    ref, ref_stats = trained(3, update="fused", matmul="fp32")
    low, stats = trained(3, update="fused", matmul="bf16")
    assert torch.backends.mkldnn.matmul.fp32_precision == before
    assert low.hidden_matmuls() == ("bf16" if hardware.bf16_matmuls_run() else "fp32")
    assert ref.hidden_matmuls() == "fp32"
    if hardware.bf16_matmuls_run():
        assert not torch.equal(flat(low), flat(ref))
        # Three Adam steps of lr 3e-4 move a weight at most ~1e-3 whatever the gradient's rounding.
        torch.testing.assert_close(flat(low), flat(ref), rtol=0, atol=2e-3)
        torch.testing.assert_close(stats, ref_stats, rtol=0.05, atol=0.05)
    else:
        assert torch.equal(flat(low), flat(ref))


def test_auto_runs_what_the_cpu_really_runs():
    """``auto`` is bf16 only where it pays; on this CPU the update's weights then differ from
    fp32, and otherwise they are fp32's bit for bit."""
    auto, _ = trained(3, update="fused")
    ref, _ = trained(3, update="fused", matmul="fp32")
    assert auto.hidden_matmuls() == ("bf16" if hardware.bf16_pays() else "fp32")
    assert torch.equal(flat(auto), flat(ref)) != hardware.bf16_pays()


@pytest.mark.parametrize("runs,amx", [(False, False), (True, False), (False, True), (True, True)])
def test_matmul_settings_resolve_by_what_runs(monkeypatch, runs, amx):
    monkeypatch.setattr(hardware, "bf16_matmuls_run", lambda: runs)
    monkeypatch.setattr(hardware, "has_amx", lambda: amx)
    assert SACConfig(matmul="auto").bf16() == (runs and amx)
    assert SACConfig(matmul="bf16").bf16() and not SACConfig(matmul="fp32").bf16()
    for matmul in ("auto", "fp32"):
        SACConfig(matmul=matmul).check_trainable()
    if runs:
        SACConfig(matmul="bf16").check_trainable()
    else:
        with pytest.raises(UsageError, match="oneDNN runs bf16 matmuls only on AMX"):
            SACConfig(matmul="bf16").check_trainable()
    learner = SACLearner(3, 1, SACConfig(hidden_sizes=[8, 8], matmul="bf16"))
    assert learner.hidden_matmuls() == ("bf16" if runs else "fp32")
    assert SACLearner(3, 1, SACConfig(hidden_sizes=[8], matmul="bf16")).hidden_matmuls() == "fp32"
    assert SACLearner(3, 1, SACConfig(update="autograd")).hidden_matmuls() == "autograd"


def test_probe_restores_the_precision_setting():
    hardware.bf16_matmuls_run.cache_clear()
    before = torch.backends.mkldnn.matmul.fp32_precision
    hardware.bf16_matmuls_run()
    assert torch.backends.mkldnn.matmul.fp32_precision == before


def test_parallel_and_compile_keep_autograd():
    torch.manual_seed(0)
    learner = SACLearner(3, 1, SACConfig(parallel_update=True))
    assert not isinstance(learner._step, sac_fused.FusedSACUpdate)
    assert not isinstance(SACLearner(3, 1, SACConfig(update="autograd"))._step, sac_fused.FusedSACUpdate)


@pytest.mark.parametrize("field,value", [("update", "jit"), ("matmul", "fp16")])
def test_bad_settings_are_one_line_errors(field, value):
    with pytest.raises(UsageError, match=f"sac.{field} must be"):
        SACConfig(**{field: value})


def test_flat_adam_direct_kernel_matches_torch_adam():
    torch.manual_seed(0)
    nets = [torch.nn.Linear(4, 3) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [FlatAdam(nets[0].parameters(), lr=1e-2), FlatAdam(nets[1].parameters(), lr=1e-2)]
    opts[1].step = opts[1].inner.step  # the reference: torch.optim.Adam's own dispatch
    for _ in range(5):
        x = torch.randn(6, 4)
        for net, opt in zip(nets, opts, strict=True):
            opt.zero_grad()
            net(x).pow(2).sum().backward()
            opt.step()
    for a, b in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
        assert torch.equal(a, b)
    assert torch.equal(opts[0].inner.state[opts[0].flat.param]["step"],
                       opts[1].inner.state[opts[1].flat.param]["step"])


def test_run_saved_before_the_keys_resumes_with_autograd(tmp_path):
    cfg = RunConfig()
    text = dump_config(cfg).replace('update = "fused"\n', "").replace('matmul = "auto"\n', "")
    assert "\nupdate =" not in text and "\nmatmul =" not in text
    (tmp_path / "config.toml").write_text(text)
    saved = load_config(tmp_path / "config.toml", saved=True)
    assert (saved.sac.update, saved.sac.matmul) == ("autograd", "fp32")
    fresh = load_config(tmp_path / "config.toml")
    assert (fresh.sac.update, fresh.sac.matmul) == ("fused", "auto")
