"""TDE's networks (paper, Fig. 2): normaliser, CycleGAN generators/discriminators, auto-encoder.

Everything works on *normalised* transition vectors ``tau = concat(s, a, r, s')`` (see
:class:`Normalizer`); :class:`TDEModel` holds the normaliser with the encoder and decoder so that
callers pass raw transitions. No batch-norm anywhere: the encoder must give the same ``v`` for a
transition alone (online, one step at a time) as inside a batch.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from nsrl.errors import UsageError
from nsrl.nn import mlp

FILE_FORMAT = "nsrl-tde"
FILE_VERSION = 1
STD_FLOOR = 1e-6  # a dimension that never varies (e.g. an always-on flag) is centred, not scaled


def tau_dim(obs_dim: int, act_dim: int) -> int:
    """Length of ``tau = concat(s, a, r, s')``."""
    return 2 * obs_dim + act_dim + 1


class Normalizer(nn.Module):
    """Raw ``tau = (s, a, r, s')`` -> per-dimension standardised ``(s, a, r, s' - s)``.

    With ``delta_obs = obs_dim`` (the default in :class:`TDEModel`) the last ``obs_dim`` entries
    are replaced by the change ``s' - s`` before standardising: a fixed invertible linear map of
    ``tau``, so nothing is lost, but one step's change -- which is where a hidden parameter shows
    (a current moves the agent by a few cm per step in a 20 m arena) -- is no longer a tiny
    fraction of ``s'``'s spread. ``delta_obs = 0`` standardises ``tau`` as it is. The statistics
    are buffers, saved with the model.
    """

    def __init__(self, dim: int, delta_obs: int = 0) -> None:
        super().__init__()
        if not 0 <= 2 * delta_obs < dim:
            raise ValueError(f"delta_obs={delta_obs} does not fit transitions of size {dim}")
        self.delta_obs = delta_obs
        self.register_buffer("mean_T", torch.zeros(dim))
        self.register_buffer("std_T", torch.ones(dim))

    def _delta(self, tau_BT: torch.Tensor, sign: float) -> torch.Tensor:
        if not self.delta_obs:
            return tau_BT
        k = self.delta_obs
        return torch.cat([tau_BT[..., :-k], tau_BT[..., -k:] + sign * tau_BT[..., :k]], dim=-1)

    @torch.no_grad()
    def fit(self, tau_NT: np.ndarray | torch.Tensor) -> Normalizer:
        """Set the statistics from all collected raw transitions (shape ``(N, T)``); returns self."""
        x = self._delta(torch.as_tensor(np.asarray(tau_NT), dtype=torch.float64), -1.0)
        std = x.std(dim=0, unbiased=False)
        self.mean_T.copy_(x.mean(dim=0))
        self.std_T.copy_(torch.where(std < STD_FLOOR, torch.ones_like(std), std))
        return self

    def forward(self, tau_BT: torch.Tensor) -> torch.Tensor:
        return (self._delta(tau_BT, -1.0) - self.mean_T) / self.std_T

    def inverse(self, x_BT: torch.Tensor) -> torch.Tensor:
        """Normalised -> raw ``(s, a, r, s')``."""
        return self._delta(x_BT * self.std_T + self.mean_T, 1.0)


class Generator(nn.Module):
    """A CycleGAN generator ``G: T_i -> T_j`` on normalised transitions, residual around identity.

    The paper's paired transitions are "the same transition but a different ``v``": the same
    ``(s, a)`` with the reward and next state of the other task. With ``keep`` = ``obs_dim +
    act_dim`` the generator therefore copies ``(s, a)`` and rewrites only ``(r, s')`` (from the
    whole ``tau``); ``keep=0`` rewrites every dimension (a plain CycleGAN). The rewrite is
    ``x + net(x)`` with the last layer initialised to zero, so a generator starts as the
    identity: cycle consistency (eq. 10) holds at step 0 and the adversarial loss (eq. 11) only
    has to learn how task ``j`` differs from task ``i``.
    """

    def __init__(self, dim: int, keep: int, layers: Sequence[int]) -> None:
        super().__init__()
        if not 0 <= keep < dim:
            raise ValueError(f"keep must be in [0, {dim}), got {keep}")
        self.keep = keep
        self.net = mlp(dim, dim - keep, layers)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, x_BT: torch.Tensor) -> torch.Tensor:
        return rewrite(x_BT, self.net(x_BT), self.keep)


def rewrite(x_BT: torch.Tensor, delta_BR: torch.Tensor, keep: int) -> torch.Tensor:
    """A generator's output: ``x``'s first ``keep`` entries as they are, the rest plus ``delta``
    (any leading axes, e.g. the pairs of :class:`StackedGenerator`)."""
    return torch.cat([x_BT[..., :keep], x_BT[..., keep:] + delta_BR], dim=-1)


class Discriminator(nn.Module):
    """A CycleGAN discriminator: one unbounded score per normalised transition (a logit for ``bce``)."""

    def __init__(self, dim: int, layers: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(dim, 1, layers)

    def forward(self, x_BT: torch.Tensor) -> torch.Tensor:
        return self.net(x_BT).squeeze(-1)


class _StackedLinear(torch.autograd.Function):
    """K linear maps on ``(K, B, in)`` at once: the products ``F.linear`` and its backward compute
    for one matrix (``addmm`` on the weight's transposed view; ``g @ W``, ``g^T @ x``, ``g.sum(0)``)
    done for K matrices by one batched call (``baddbmm``, ``bmm``, a sum over an axis).

    A layer with one output is the exception: ``F.linear`` computes it as a matrix-vector product,
    whose bits a batched product does not give, so its forward goes one matrix at a time. On the
    2-core AMD host (MKL, AVX2, one thread) the result is then that of the K networks alone, bit
    for bit, at the shapes of every shipped config (``python benchmarks/cyclegan_pairs.py
    --check-bits``); at other shapes, alignments, thread counts or hosts a batched product may
    round differently in the last bits (it is the same computation).
    """

    @staticmethod
    def forward(ctx: Any, x_KBI: torch.Tensor, w_KOI: torch.Tensor, b_KO: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x_KBI, w_KOI)
        if w_KOI.shape[1] == 1:
            return torch.stack([F.linear(x, w, b) for x, w, b in zip(x_KBI, w_KOI, b_KO, strict=True)])
        return torch.baddbmm(b_KO.unsqueeze(1), x_KBI, w_KOI.transpose(1, 2))

    @staticmethod
    def backward(ctx: Any, g_KBO: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x_KBI, w_KOI = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad
        return (torch.bmm(g_KBO, w_KOI) if need_x else None,
                torch.bmm(g_KBO.transpose(1, 2), x_KBI) if need_w else None,
                g_KBO.sum(1) if need_b else None)


class StackedMLP(nn.Module):
    """K MLPs of one shape (:func:`nsrl.nn.mlp`) as one: each layer's K weights stacked on a first
    axis and applied to ``(K, B, in)`` in one batched product, so the fixed cost of an op is paid
    once for K networks (the CycleGANs of a fit's task pairs, trained side by side).

    Outputs and gradients are those of the K networks evaluated one at a time (bit for bit where
    :class:`_StackedLinear` says). Unlike :class:`nsrl.agents.networks.EnsembleMLP`, whose weights
    are drawn in its own layout, it starts from existing ``nn.Linear`` layers and keeps their
    ``(out, in)`` layout, which is what reproduces their bits; :meth:`copy_to` writes the trained
    weights back into them.
    """

    def __init__(self, mlps: Sequence[nn.Sequential]) -> None:
        super().__init__()
        for seq in mlps:
            kinds = [type(m) for m in seq]
            if kinds != [nn.Linear, nn.ReLU] * (len(kinds) // 2) + [nn.Linear] or any(
                    m.bias is None for m in seq if isinstance(m, nn.Linear)):
                raise ValueError("StackedMLP stacks nsrl.nn.mlp networks (Linear with bias, ReLU between)")
        layers = [[m for m in seq if isinstance(m, nn.Linear)] for seq in mlps]
        shapes = {tuple(tuple(lin.weight.shape) for lin in one) for one in layers}
        if len(shapes) != 1:
            raise ValueError("StackedMLP stacks networks of one shape")
        depth = range(len(layers[0]))
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([one[i].weight.detach() for one in layers])) for i in depth)
        self.biases = nn.ParameterList(
            nn.Parameter(torch.stack([one[i].bias.detach() for one in layers])) for i in depth)

    def forward(self, x_KBI: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x_KBI = _StackedLinear.apply(x_KBI, w, b)
            if i < last:
                x_KBI = torch.relu(x_KBI)
        return x_KBI

    @torch.no_grad()
    def copy_to(self, k: int, seq: nn.Sequential) -> None:
        """Network ``k``'s weights into ``seq`` (one of the networks it was stacked from)."""
        linears = [m for m in seq if isinstance(m, nn.Linear)]
        for lin, w, b in zip(linears, self.weights, self.biases, strict=True):
            lin.weight.copy_(w[k])
            lin.bias.copy_(b[k])


class StackedGenerator(nn.Module):
    """K :class:`Generator` s of one shape on ``(K, B, T)`` (:class:`StackedMLP`)."""

    def __init__(self, gens: Sequence[Generator]) -> None:
        super().__init__()
        self.keep = gens[0].keep
        self.net = StackedMLP([g.net for g in gens])

    def forward(self, x_KBT: torch.Tensor) -> torch.Tensor:
        return rewrite(x_KBT, self.net(x_KBT), self.keep)

    def copy_to(self, gens: Sequence[Generator]) -> None:
        for k, g in enumerate(gens):
            self.net.copy_to(k, g.net)


class StackedDiscriminator(nn.Module):
    """K :class:`Discriminator` s of one shape: ``(K, B, T)`` -> scores ``(K, B)``."""

    def __init__(self, discs: Sequence[Discriminator]) -> None:
        super().__init__()
        self.net = StackedMLP([d.net for d in discs])

    def forward(self, x_KBT: torch.Tensor) -> torch.Tensor:
        return self.net(x_KBT).squeeze(-1)


class Encoder(nn.Module):
    """``enc(tau) -> (u, v)``: time-invariant ``u_BU`` and time-variant ``v_BV`` (unbounded, linear heads).

    ``split=True`` gives ``u`` and ``v`` separate MLP trunks, so eq. 8's pull towards features
    shared by paired transitions acts on ``u``'s trunk alone (see ``TDEConfig.split_encoder``);
    ``split=False`` is one trunk with both heads.
    """

    def __init__(self, dim: int, u_dim: int, v_dim: int, layers: Sequence[int], split: bool = True) -> None:
        super().__init__()
        self.u_dim, self.v_dim, self.split = u_dim, v_dim, split
        if split:
            self.net_u = mlp(dim, u_dim, layers)
            self.net_v = mlp(dim, v_dim, layers)
        else:
            self.net = mlp(dim, u_dim + v_dim, layers)

    def forward(self, x_BT: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.split:
            return self.net_u(x_BT), self.net_v(x_BT)
        out = self.net(x_BT)
        return out[:, : self.u_dim], out[:, self.u_dim :]

    def u(self, x_BT: torch.Tensor) -> torch.Tensor:
        """``forward(x)[0]``; with split trunks, without evaluating ``v``'s."""
        return self.net_u(x_BT) if self.split else self(x_BT)[0]

    def v(self, x_BT: torch.Tensor) -> torch.Tensor:
        """``forward(x)[1]``; with split trunks, without evaluating ``u``'s."""
        return self.net_v(x_BT) if self.split else self(x_BT)[1]


class Decoder(nn.Module):
    """``dec(u, v) -> tau`` (normalised); ``dec(u, 0)`` is the time-invariant reconstruction of eq. 7."""

    def __init__(self, dim: int, u_dim: int, v_dim: int, layers: Sequence[int]) -> None:
        super().__init__()
        self.u_dim, self.v_dim = u_dim, v_dim
        self.net = mlp(u_dim + v_dim, dim, layers)

    def forward(self, u_BU: torch.Tensor, v_BV: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([u_BU, v_BV], dim=-1))

    def invariant(self, u_BU: torch.Tensor) -> torch.Tensor:
        """``dec(u, 0)``: the reconstruction from the time-invariant code alone (eq. 7)."""
        return self(u_BU, u_BU.new_zeros(u_BU.shape[0], self.v_dim))


class TDEModel(nn.Module):
    """The fitted task decomposition: normaliser + encoder + decoder (paper, Fig. 2 right).

    Args:
        obs_dim: length of a (flattened) observation.
        act_dim: length of an action vector (a discrete action is one-hot, ``act_dim = n``).
        u_dim: size of the time-invariant code ``u``.
        v_dim: size of the time-variant code ``v`` (the task embedding the agent consumes).
        layers: inner layer widths of the encoder's trunks and of the decoder.
        discrete: whether actions are indices to one-hot encode (``infer_v`` takes an int then).
        hidden_names: names of the hidden parameters of the env it was fitted on (informative).
        delta_next: encode ``s' - s`` instead of ``s'`` (see :class:`Normalizer`).
        split_encoder: separate encoder trunks for ``u`` and ``v``.
        v_noise_std: within-task spread of ``v`` per dimension, as the fit measured it.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        u_dim: int,
        v_dim: int,
        layers: Sequence[int],
        discrete: bool = False,
        hidden_names: Sequence[str] = (),
        delta_next: bool = True,
        split_encoder: bool = True,
        v_noise_std: Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.u_dim, self.v_dim = int(u_dim), int(v_dim)
        self.layers = tuple(int(h) for h in layers)
        self.discrete = bool(discrete)
        self.hidden_names = tuple(hidden_names)
        self.delta_next = bool(delta_next)
        dim = tau_dim(self.obs_dim, self.act_dim)
        self.normalizer = Normalizer(dim, self.obs_dim if self.delta_next else 0)
        self.split_encoder = bool(split_encoder)
        #: Within-task standard deviation of ``v`` per dimension, measured by the fit on its own
        #: fixed tasks (``None`` for files written before it was kept); :class:`~nsrl.tde.filter.VFilter`
        #: uses it to tell a change of task from noise.
        self.v_noise_std = None if v_noise_std is None else [float(x) for x in v_noise_std]
        self.encoder = Encoder(dim, self.u_dim, self.v_dim, self.layers, self.split_encoder)
        self.decoder = Decoder(dim, self.u_dim, self.v_dim, self.layers)

    @property
    def tau_dim(self) -> int:
        return tau_dim(self.obs_dim, self.act_dim)

    def config(self) -> dict[str, Any]:
        return {
            "obs_dim": self.obs_dim, "act_dim": self.act_dim, "u_dim": self.u_dim, "v_dim": self.v_dim,
            "layers": list(self.layers), "discrete": self.discrete, "hidden_names": list(self.hidden_names),
            "delta_next": self.delta_next, "split_encoder": self.split_encoder,
            "v_noise_std": self.v_noise_std,
        }

    # -- inference ------------------------------------------------------------------------------
    def encode(self, tau_BT: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw transitions ``(B, T)`` -> ``(u_BU, v_BV)``."""
        if tau_BT.dim() != 2 or tau_BT.shape[-1] != self.tau_dim:
            raise ValueError(f"expected transitions of shape (B, {self.tau_dim}), got {tuple(tau_BT.shape)}")
        return self.encoder(self.normalizer(tau_BT))

    def transition(self, s: Any, a: Any, r: float, s2: Any) -> np.ndarray:
        """``tau = concat(s, a, r, s')`` as float32 (a discrete action becomes one-hot)."""
        s_O = np.asarray(s, dtype=np.float32).reshape(-1)
        s2_O = np.asarray(s2, dtype=np.float32).reshape(-1)
        if self.discrete:
            a_A = np.zeros(self.act_dim, dtype=np.float32)
            a_A[int(np.asarray(a).reshape(()))] = 1.0
        else:
            a_A = np.asarray(a, dtype=np.float32).reshape(-1)
        if s_O.size != self.obs_dim or s2_O.size != self.obs_dim or a_A.size != self.act_dim:
            raise ValueError(
                f"transition shapes obs {s_O.size}/{s2_O.size}, action {a_A.size} do not match the"
                f" model's obs_dim {self.obs_dim}, act_dim {self.act_dim}"
            )
        return np.concatenate([s_O, a_A, np.array([r], dtype=np.float32), s2_O])

    @torch.no_grad()
    def infer_v(self, s: Any, a: Any, r: float, s2: Any) -> np.ndarray:
        """``v`` of ONE transition ``(s, a, r, s')``, shape ``(v_dim,)`` float32 (for online use)."""
        tau_1T = torch.from_numpy(self.transition(s, a, r, s2))[None]
        return self.encoder.v(self.normalizer(tau_1T))[0].numpy().astype(np.float32)

    # -- files ----------------------------------------------------------------------------------
    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        """Write config, normalisation statistics and weights to ``path`` (temp file + atomic rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "format": FILE_FORMAT, "version": FILE_VERSION, "config": self.config(),
            "state_dict": {k: v.detach().clone() for k, v in self.state_dict().items()},
            "extra": extra or {},
        }
        tmp = path.with_name(path.name + ".tmp")
        torch.save(payload, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path, obs_dim: int | None = None, act_dim: int | None = None) -> TDEModel:
        """Read a file written by :meth:`save`; with ``obs_dim``/``act_dim``, check they match."""
        model, _ = load_with_extra(path, obs_dim=obs_dim, act_dim=act_dim)
        return model


def load_with_extra(
    path: str | Path, obs_dim: int | None = None, act_dim: int | None = None
) -> tuple[TDEModel, dict[str, Any]]:
    """Like :meth:`TDEModel.load`, also returning the ``extra`` dict saved with it (fit config, ...)."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"no TDE model file {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unreadable file is the user's error here
        raise UsageError(f"cannot read TDE model {str(path)!r}: {type(e).__name__}") from None
    if not isinstance(payload, dict) or payload.get("format") != FILE_FORMAT:
        raise UsageError(f"{str(path)!r} is not an nsrl TDE model file")
    if payload.get("version") != FILE_VERSION:
        raise UsageError(
            f"{str(path)!r} has TDE file version {payload.get('version')}, expected {FILE_VERSION}"
        )
    cfg = payload["config"]
    mismatch = (obs_dim is not None and obs_dim != cfg["obs_dim"]) or (
        act_dim is not None and act_dim != cfg["act_dim"]
    )
    if mismatch:
        raise UsageError(
            f"TDE model {str(path)!r} was fitted for obs_dim={cfg['obs_dim']}, act_dim={cfg['act_dim']};"
            f" this env has obs_dim={obs_dim}, act_dim={act_dim}"
        )
    cfg = dict(cfg)
    if "hidden" in cfg:  # files written before the widths were called ``layers``
        cfg["layers"] = cfg.pop("hidden")
    model = TDEModel(**cfg)
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return model, payload.get("extra", {})
