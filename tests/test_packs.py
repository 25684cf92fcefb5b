"""Packs: K seeds' SAC learners stacked into one, each seed's numbers its own. A seed's weights
and statistics are the same, bit for bit, in a pack of one and in a pack of ten."""

import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import pytest
import torch

from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.errors import UsageError

CFG = SACConfig(hidden_sizes=[32, 32], batch_size=32)  # a multiple of 32: docs/performance.md


@pytest.fixture(autouse=True)
def one_thread():
    """Bit for bit holds at one torch thread (what sweeps give each run): with more, oneDNN splits
    one seed's matmul across threads differently in a pack of one than in a pack of several."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
SEEDS = [3, 11, 4, 25, 8, 0, 19, 7, 30, 2]  # a pack of ten


def gens(seeds):
    return [torch.Generator().manual_seed(s) for s in seeds]


def seed_batch(seed: int, step: int, b: int = 32, obs: int = 5, act: int = 2) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed * 1000 + step)
    return [torch.randn(b, obs, generator=g), torch.rand(b, act, generator=g) * 2 - 1,
            torch.randn(b, generator=g), torch.randn(b, obs, generator=g),
            (torch.rand(b, generator=g) < 0.1).float()]


def stacked(seeds, step) -> Batch:
    parts = [seed_batch(s, step) for s in seeds]
    return Batch(*(torch.stack(ts) for ts in zip(*parts, strict=True)))


def member(learner: SACLearner, k: int) -> list[torch.Tensor]:
    """Seed ``k``'s parameters: its actor member, its two critics and their targets, log_alpha."""
    out = [p[k] for p in learner.actor.parameters()]
    out += [p[2 * k:2 * k + 2] for p in [*learner.critic.parameters(), *learner.critic_target.parameters()]]
    return [*out, learner.log_alpha.reshape(-1)[k]]


def test_a_seed_learns_the_same_in_a_pack_of_one_and_a_pack_of_ten():
    pack = SACLearner(5, 2, CFG, seeds=len(SEEDS), generators=gens(SEEDS))
    alone = {s: SACLearner(5, 2, CFG, seeds=1, generators=gens([s])) for s in SEEDS}
    for k, s in enumerate(SEEDS):  # the same initial weights
        assert all(torch.equal(a, b) for a, b in zip(member(pack, k), member(alone[s], 0), strict=True))
    for step in range(6):
        stats = pack.update(stacked(SEEDS, step))
        assert stats.shape == (len(SEEDS), 5)
        for k, s in enumerate(SEEDS):
            own = alone[s].update(stacked([s], step))
            assert torch.equal(stats[k], own[0]), (step, s)
    for k, s in enumerate(SEEDS):
        assert all(torch.equal(a, b) for a, b in zip(member(pack, k), member(alone[s], 0), strict=True))
    # and the seeds did learn different things
    assert not torch.equal(member(pack, 0)[0], member(pack, 1)[0])


def test_a_one_seed_batch_without_a_seed_axis_is_a_pack_of_one():
    a = SACLearner(5, 2, CFG, seeds=1, generators=gens([7]))
    b = SACLearner(5, 2, CFG, seeds=1, generators=gens([7]))
    for step in range(3):
        two_d = a.update(Batch(*seed_batch(7, step)))
        three_d = b.update(stacked([7], step))
        assert two_d.shape == (5,) and torch.equal(two_d, three_d[0])


def test_a_pack_takes_the_fused_update_and_a_generator_per_seed():
    with pytest.raises(UsageError, match=r"a pack of seeds trains with sac.update = 'fused'"):
        SACLearner(5, 2, SACConfig(update="autograd"), seeds=2, generators=gens([1, 2]))
    with pytest.raises(ValueError, match="needs 3 generators"):
        SACLearner(5, 2, CFG, seeds=3, generators=gens([1, 2]))


def same(a, b) -> bool:
    """Nested states equal, tensors bit for bit."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
    return a == b


def test_a_seeds_state_in_a_pack_is_its_state_alone_and_a_pack_can_be_put_together_from_them():
    pack = SACLearner(5, 2, CFG, seeds=len(SEEDS), generators=gens(SEEDS))
    alone = {s: SACLearner(5, 2, CFG, seeds=1, generators=gens([s])) for s in SEEDS}
    for k, s in enumerate(SEEDS):
        assert same(pack.seed_state(k), alone[s].state_dict())  # before any step: no optimizer state
    for step in range(3):
        pack.update(stacked(SEEDS, step))
        for s in SEEDS:
            alone[s].update(stacked([s], step))
    for k, s in enumerate(SEEDS):
        assert same(pack.seed_state(k), alone[s].state_dict()), s
    # A new pack of the seeds in another order, from the single learners' states, goes on as they do.
    order = [25, 3, 11]
    again = SACLearner(5, 2, CFG, seeds=3, generators=gens([0, 0, 0]))  # their states come with the seeds
    for k, s in enumerate(order):
        again.load_seed_state(k, alone[s].state_dict())
    for step in range(3, 5):
        stats = again.update(stacked(order, step))
        for k, s in enumerate(order):
            assert torch.equal(stats[k], alone[s].update(stacked([s], step))[0])
    for k, s in enumerate(order):
        assert same(again.seed_state(k), alone[s].state_dict())


# -- nsrl train --seeds: a pack's folders are single runs' ------------------------------------------
from conftest import FAST, PENDULUM, nsrl  # noqa: E402

from nsrl.experiments.checkpoint import list_checkpoints  # noqa: E402

ARGS = [*PENDULUM, "--steps", 600, "--checkpoint-every", 200, "--eval-every", 400, "--eval-episodes", 1,
        "--dynamics", "high", *FAST]


def rows(run):
    return [line.rsplit(",", 1)[0] for line in (run / "metrics.csv").read_text().splitlines()]  # no wall time


@pytest.mark.parametrize("agent", ["sac", "oracle"])
def test_each_seed_of_a_pack_writes_what_its_single_run_writes(tmp_path, agent):
    p = nsrl("train", *ARGS, "--agent", agent, "--seeds", "5-6,9", "--out", tmp_path / "pack")
    assert "run folders:" in p.stdout
    for seed in (5, 9):
        nsrl("train", *ARGS, "--agent", agent, "--seed", seed, "--out", tmp_path / f"alone-{seed}")
        packed, alone = tmp_path / "pack" / f"seed-{seed}", tmp_path / f"alone-{seed}"
        assert rows(packed) == rows(alone) and len(rows(packed)) == 5  # 3 episodes, 2 evaluations
        assert (packed / "config.toml").read_text() == (alone / "config.toml").read_text()
        assert [c.name for c in list_checkpoints(packed / "checkpoints")] == \
            [c.name for c in list_checkpoints(alone / "checkpoints")]
    assert rows(tmp_path / "pack" / "seed-5") != rows(tmp_path / "pack" / "seed-6")
    record = (tmp_path / "pack" / "seed-6" / "provenance.jsonl").read_text()
    assert '"pack": [5, 6, 9]' in record
    assert nsrl("eval", tmp_path / "pack" / "seed-6", "--episodes", 1).returncode == 0


def test_a_killed_pack_resumes_every_seed_exactly(tmp_path):
    """SIGKILL a pack's process past its seeds' first checkpoints; the resumed seeds' rows equal
    those of a pack that was never interrupted."""
    args = [*PENDULUM, "--agent", "sac", "--steps", 1200, "--checkpoint-every", 300, "--eval-every", 0,
            "--dynamics", "high", *FAST, "--seeds", "1,2"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    nsrl("train", *args, "--out", whole)
    cmd = [sys.executable, "-m", "nsrl.cli", "train", *map(str, args), "--out", str(killed)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not all(
                list_checkpoints(killed / f"seed-{s}" / "checkpoints") for s in (1, 2)):
            time.sleep(0.05)
        time.sleep(0.3)  # on past the checkpoints: rows that the resume must cut
        assert proc.poll() is None, "the pack finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert all(len(rows(killed / f"seed-{s}")) < len(rows(whole / f"seed-{s}")) for s in (1, 2))
    p = nsrl("train", "--resume", killed)
    assert "resuming the pack" in p.stderr and "at step" in p.stderr
    for s in (1, 2):
        assert rows(killed / f"seed-{s}") == rows(whole / f"seed-{s}")


@pytest.mark.parametrize("args, message", [
    (["--seeds", "3-1"], "bad --seeds '3-1'"),
    (["--seeds", "1,1"], "names a seed twice"),
    (["--seeds", "1-2", "--seed", "3"], "give --seed or --seeds, not both"),
    (["--seeds", "1-2", "--agent", "lilac"], "agent 'lilac' does not train in packs yet"),
    (["--seeds", "1-2", "--steps", "0"], "--steps must be positive"),
])
def test_a_bad_pack_is_one_line_and_writes_nothing(tmp_path, args, message):
    p = nsrl("train", *PENDULUM, "--agent", "sac", "--out", tmp_path / "p", *args, check=False)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "p").exists()


def test_a_pack_is_not_written_into_a_single_runs_folder(tmp_path):
    nsrl("train", *ARGS, "--agent", "sac", "--steps", 200, "--out", tmp_path / "run")
    p = nsrl("train", *ARGS, "--agent", "sac", "--seeds", "1-2", "--out", tmp_path / "run", check=False)
    assert p.returncode == 2 and "holds a single run" in p.stderr


def test_the_python_api_trains_a_pack(tmp_path):
    import nsrl as api

    out = api.train("Pendulum-v1", agent="oracle", steps=400, seeds=[3, 4], out=tmp_path / "p",
                    env={"hidden": ["m=0.5:2.0"]}, train={"checkpoint_every": 200, "threads": 1},
                    sac={"hidden_sizes": [16], "batch_size": 16, "learning_starts": 50})
    assert out == tmp_path / "p" and len(rows(out / "seed-3")) == 3 and len(rows(out / "seed-4")) == 3


class Faulty(gym.Wrapper):
    """Pendulum that, for one reset seed, crashes (or gives a NaN reward) at a given step."""

    def __init__(self, how: dict[int, tuple[str, int]]):
        import nsrl as api

        super().__init__(api.make_env("Pendulum-v1", hidden=["m=0.5:2.0"]))
        self.how, self.mode, self.t = how, None, 0

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.mode = self.how.get(seed)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self.t += 1
        obs, r, term, trunc, info = self.env.step(action)
        if self.mode and self.t >= self.mode[1]:
            if self.mode[0] == "crash":
                raise RuntimeError("the simulator fell over")
            r = float("nan")
        return obs, r, term, trunc, info


def test_a_failing_seed_ends_alone_and_the_others_go_on_exactly(tmp_path):
    import nsrl as api
    from nsrl.errors import RunsFailed

    how = {2: ("crash", 150), 3: ("nan", 250)}
    opts = dict(agent="sac", steps=400, env={"hidden": ["m=0.5:2.0"]},
                train={"checkpoint_every": 200, "eval_every": 0, "threads": 1},
                sac={"hidden_sizes": [16], "batch_size": 32, "learning_starts": 100})
    with pytest.raises(RunsFailed) as e:
        api.train(lambda: Faulty(how), seeds=[1, 2, 3, 4], out=tmp_path / "p", **opts)
    text = str(e.value)
    assert "seed-2 failed at step 149: RuntimeError: the simulator fell over" in text
    assert "seed-3 failed at step" in text and "not finite" in text
    for seed in (1, 4):
        api.train(lambda: Faulty(how), seed=seed, out=tmp_path / f"alone-{seed}", **opts)
        assert rows(tmp_path / "p" / f"seed-{seed}") == rows(tmp_path / f"alone-{seed}")
    assert not list_checkpoints(tmp_path / "p" / "seed-2" / "checkpoints")  # it never reached 200


def test_a_pack_too_big_for_the_free_memory_is_refused_before_it_is_built(tmp_path, monkeypatch):
    from nsrl import hardware

    monkeypatch.setattr(hardware, "available_memory", lambda: 8 * 2**20)  # 8 MiB free
    p = nsrl("train", *ARGS, "--agent", "sac", "--seeds", "0-9", "--set", "sac.buffer_size=100000",
             "--steps", 100000, "--out", tmp_path / "p", check=False)
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1
    # Pendulum: 3 observations, 1 action: 36 bytes a transition, 10^5 of them
    assert "a pack of 10 sac seeds needs about 35 MiB (replay buffer 3 MiB, networks" in p.stderr
    assert "8 MiB is free" in p.stderr
    assert not (tmp_path / "p").exists()


def test_the_replay_buffer_holds_no_more_than_the_run_can_fill():
    from nsrl.agents import SACAgent, SpaceSpec
    from nsrl.envs import make_env

    spec = SpaceSpec.from_env(make_env("Pendulum-v1", hidden=["m=0.5:2.0"]))
    assert SACAgent(spec, SACConfig(), 0, total_steps=30_000).buffer.capacity == 30_001
    assert SACAgent(spec, SACConfig(buffer_size=1000), 0, total_steps=30_000).buffer.capacity == 1000
    assert SACAgent(spec, SACConfig(), 0).buffer.capacity == 1_000_000


@pytest.mark.parametrize("args, message", [
    (["--agent", "sac", "--device", "tpu"], "train.device must be cpu or cuda[:N], got 'tpu'"),
    (["--agent", "lilac", "--device", "cuda"], "agent 'lilac' trains on the CPU only"),
    pytest.param(["--agent", "sac", "--device", "cuda"], "sees no CUDA device",
                 marks=pytest.mark.skipif(torch.cuda.is_available(), reason="this torch has CUDA")),
])
def test_a_device_that_is_not_there_or_not_for_the_agent_is_one_line(tmp_path, args, message):
    p = nsrl("train", *PENDULUM, "--steps", 100, "--out", tmp_path / "r", *args, check=False)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("adam", [True, False])
def test_ogd_in_a_pack_projects_each_seed_against_its_own_window_as_alone(adam):
    from nsrl.optim import FlatAdam
    from nsrl.optim.ogd import PackOGD, SlidingWindowOGD

    seeds = [2, 5, 9]

    def params(seed_list: list[int]) -> list[torch.nn.Parameter]:
        gs = [torch.Generator().manual_seed(s) for s in seed_list]
        return [torch.nn.Parameter(torch.cat([torch.randn(1, *shape, generator=g) for g in gs]))
                for shape in ((6, 4), (3,))]

    base = FlatAdam if adam else None
    packed = params(seeds)
    pack = PackOGD(packed, len(seeds), window=3, lr=0.01, base=base, dtype=torch.float32)
    alone = {s: params([s]) for s in seeds}
    single = {s: SlidingWindowOGD(alone[s], window=3, lr=0.01, base=base, dtype=torch.float32) for s in seeds}
    for step in range(6):
        for k, s in enumerate(seeds):
            g = torch.Generator().manual_seed(1000 * s + step)
            grads = [torch.randn(p.shape[1:], generator=g) for p in packed]
            for p, q, gr in zip(packed, alone[s], grads, strict=True):
                p.grad[k] = gr
                q.grad[0] = gr
            single[s].step()
        pack.step()
        for k, s in enumerate(seeds):
            assert all(torch.equal(p[k], q[0]) for p, q in zip(packed, alone[s], strict=True)), (step, s)
    for k, s in enumerate(seeds):
        assert same(pack.seed_state_dict(k, len(seeds)), single[s].state_dict())
        assert pack.pop_removed_mean(k) == single[s].pop_removed_mean()


TINY_TDE = ["--set", "tde.fit.fits=1", "--set", "tde.fit.tasks=3", "--set", "tde.fit.transitions=50",
            "--set", "tde.fit.gan_steps=10", "--set", "tde.fit.ae_steps=10"]


@pytest.mark.parametrize("agent, extra", [("tde-ogd", []), ("te-ogd", ["--set", "tde.refit_at=[300]",
                                                                       "--set", "tde.refit_tasks=2",
                                                                       "--set", "tde.refit_transitions=40",
                                                                       "--set", "tde.refit_ae_steps=5"])])
def test_tde_agents_pack_too_each_seed_with_its_own_tde_and_ogd_window(tmp_path, agent, extra):
    args = [*ARGS, "--agent", agent, *TINY_TDE, *extra]
    nsrl("train", *args, "--seeds", "3,4", "--out", tmp_path / "pack")
    nsrl("train", *args, "--seed", 4, "--out", tmp_path / "alone")
    assert rows(tmp_path / "pack" / "seed-4") == rows(tmp_path / "alone")
    assert rows(tmp_path / "pack" / "seed-3") != rows(tmp_path / "pack" / "seed-4")
    assert (tmp_path / "pack" / "seed-3" / "tde.pt").is_file()


def test_an_actor_saved_before_packs_loads_as_a_one_member_ensemble():
    from nsrl.agents.networks import TanhGaussianActor
    from nsrl.nn import mlp

    old = mlp(5, 4, [16, 16])  # the trunk as it was saved: nn.Sequential of nn.Linear, (out, in)
    state = {f"trunk.{k}": v for k, v in old.state_dict().items()}
    actor = TanhGaussianActor(5, 2, [16, 16])
    actor.load_state_dict(state)
    x = torch.randn(7, 5)
    mean, _ = actor.dist_params(x)
    assert torch.allclose(mean, old(x).chunk(2, dim=-1)[0], atol=1e-6)
