"""One run: build env and agent, train, evaluate, checkpoint, resume.

The run folder is the unit (as in Dopamine): ``config.toml`` (fully resolved), ``metrics.csv``,
TensorBoard events under ``tb/``, ``checkpoints/`` and ``provenance.jsonl`` (git commit, versions
and command line of every start and resume, :mod:`nsrl.experiments.provenance`). Checkpoints are
taken at the first episode end after every ``checkpoint_every`` steps, where the env holds no
mid-episode state, so a resumed run continues *exactly* as an uninterrupted one would (same
``metrics.csv``).
"""

from __future__ import annotations

import contextlib
import copy
import os
import shutil
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from nsrl import hardware
from nsrl.agents import PACK_MEMORY, PACKS, Agent, AgentBuild, SpaceSpec, make_agent, make_pack
from nsrl.agents.base import Pack
from nsrl.envs.registration import make_env
from nsrl.errors import RunsFailed, SeedFailed, UsageError
from nsrl.experiments import provenance
from nsrl.experiments.checkpoint import env_state, load_env_state, load_latest, save_checkpoint
from nsrl.experiments.config import RunConfig, dump_config, load_config
from nsrl.experiments.logger import MetricsCSV, TensorBoard
from nsrl.experiments.run_folder import RUN_FILES, RunFolder
from nsrl.progress import Display, Task
from nsrl.rollout import Rollout, evaluate

EnvFactory = Callable[[], gym.Env]
EVAL_SEED_OFFSET = 1_000_003


class SingleEnv:
    """A factory that hands out one given env instance (``nsrl.train(env_instance, ...)``).

    A run on it has no second env: evaluation during training would reset and re-seed the
    training env mid-run, and a TDE fit would pin its tasks, so :class:`Run` refuses both.
    """

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    def __call__(self) -> gym.Env:
        return self.env


def env_factory(cfg: RunConfig) -> EnvFactory:
    """A function making the configured env (validated on the first call)."""
    e = cfg.env

    def make(render_mode: str | None = None) -> gym.Env:
        return make_env(
            e.id,
            hidden=e.hidden or None,
            dynamics=e.dynamics,
            uncertainty=e.uncertainty,
            task=e.task or None,
            reset_each_episode=e.reset_each_episode,
            change_at=e.change_at,
            env_kwargs=e.kwargs,
            render_mode=render_mode,
        )

    return make


MAX_SEED = 2**32 - 1  # what numpy, gymnasium and torch all take


def check_seed(seed: int, flag: str = "--seed") -> int:
    """``seed`` if it is a seed every library here accepts; a one-line UsageError otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise UsageError(f"{flag} must be an integer in [0, {MAX_SEED}], got {seed!r}")
    return seed


def smoke_test(make: EnvFactory) -> None:
    """Reset and step a throwaway env of the run's kind, so that an env that fails (a bad keyword
    value, say) fails before the run folder is written, in one line."""
    env = make()
    try:
        env.reset(seed=0)
        env.step(env.action_space.sample())
    except UsageError:
        raise
    except Exception as e:  # the env's own error, whatever it is: the user's input caused it
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise UsageError(f"the env fails on its first step: {type(e).__name__}: {first}") from None
    finally:
        env.close()


def validate(cfg: RunConfig) -> None:
    t = cfg.train
    for name in ("steps", "checkpoint_every", "log_every", "eval_episodes"):
        if getattr(t, name) <= 0:
            raise UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(t, name)}")
    if t.eval_every < 0 or t.threads < 0:
        raise UsageError("--eval-every and --threads must not be negative")
    check_seed(t.seed)
    if t.matmul_precision not in ("highest", "high", "medium"):
        raise UsageError(f"matmul_precision must be highest|high|medium, got {t.matmul_precision!r}")
    check_device(t.device, cfg.agent)
    for name in cfg.agent_sections():  # each section checks its own values (set after it was made, too)
        check = getattr(getattr(cfg, name), "__post_init__", None)
        if check is not None:
            check()


DEVICE_AGENTS = ("sac", "oracle")
"""The agents that train on a device other than the CPU (``train.device``)."""


def check_device(device: str, agent: str) -> None:
    """``train.device`` names a device torch has here and the agent can use; one line otherwise."""
    try:
        d = torch.device(device)
    except (RuntimeError, TypeError):
        raise UsageError(f"train.device must be cpu or cuda[:N], got {device!r}") from None
    if d.type == "cpu":
        return
    if d.type != "cuda":
        raise UsageError(f"train.device must be cpu or cuda[:N], got {device!r}")
    if agent and agent not in DEVICE_AGENTS:
        raise UsageError(f"agent {agent!r} trains on the CPU only ({', '.join(DEVICE_AGENTS)} take"
                         " train.device)")
    if not torch.cuda.is_available():
        raise UsageError(f"train.device = {device!r}: this torch ({torch.__version__}) sees no CUDA device;"
                         " use cpu")
    if d.index is not None and d.index >= torch.cuda.device_count():
        raise UsageError(f"train.device = {device!r}: there are {torch.cuda.device_count()} CUDA devices")


def configure_torch(cfg: RunConfig) -> None:
    threads = cfg.train.threads or min(2, len(os.sched_getaffinity(0)))
    torch.set_num_threads(threads)
    torch.set_float32_matmul_precision(cfg.train.matmul_precision)
    torch.set_flush_denormal(True)  # tiny Adam moments must not fall onto the slow denormal path


def holds_run(out: Path) -> bool:
    return RunFolder(out).holds_run()


@dataclass
class Loop:
    """Counters the training loop carries (all checkpointed)."""

    step: int = 0
    episode: int = 0
    evals: int = 0
    next_checkpoint: int = 0
    next_eval: int = 0
    wall: float = 0.0


class Run:
    """A training run in folder ``out``; :meth:`train` runs it to ``cfg.train.steps``."""

    def __init__(
        self, cfg: RunConfig, out: Path, make: EnvFactory | None = None, resuming: bool = False,
        agent: Agent | None = None,
    ) -> None:
        validate(cfg)
        single = isinstance(make, SingleEnv)
        self.cfg, self.out = cfg, out
        self.make = make or env_factory(cfg)
        self.env = self.make()
        self.spec = SpaceSpec.from_env(self.env)
        configure_torch(cfg)  # before the agent: a TDE agent fits its TDE while being built
        torch.manual_seed(cfg.train.seed)  # network initialisation
        # A resumed agent finds its artifacts (e.g. a fitted TDE) in the run folder. An env
        # instance is no factory of fresh envs (agents that need one, e.g. to fit a TDE, refuse).
        build = AgentBuild.of(cfg.agent, self.spec, cfg, cfg.train.seed, None if single else self.make,
                              out if resuming else None)
        self.agent: Agent = agent if agent is not None else make_agent(cfg.agent, build)  # a pack's seed
        self.eval_env: gym.Env | None = None
        self.loop = Loop(
            next_checkpoint=cfg.train.checkpoint_every, next_eval=cfg.train.eval_every or -1
        )

    def numerics(self) -> dict[str, Any]:
        """What this run computes in beyond the CPU's part (for its provenance)."""
        return {"train.matmul_precision": self.cfg.train.matmul_precision, **self.agent.numerics()}

    # -- the loop ------------------------------------------------------------------------------
    def train(self, resume_state: dict[str, Any] | None = None) -> Path:
        """Train to ``cfg.train.steps`` (from ``resume_state``, a checkpoint, if given)."""
        train_together([self], [resume_state])
        return self.out

    def _evaluate_into(self, metrics: MetricsCSV, tb: TensorBoard, t_start: float) -> None:
        if self.eval_env is None:
            self.eval_env = self.make()
            self.eval_env.reset(seed=self.cfg.train.seed + EVAL_SEED_OFFSET)
        results = evaluate(self.agent, self.eval_env, self.cfg.train.eval_episodes)
        mean_ret = statistics.fmean(r for r, _ in results)
        mean_len = statistics.fmean(n for _, n in results)
        wall = time.perf_counter() - t_start
        metrics.write(self.loop.step, self.loop.evals, mean_ret, round(mean_len), "eval", wall)
        tb.scalars({"eval/return": mean_ret, "eval/length": mean_len}, self.loop.step)
        self.loop.evals += 1

    # -- checkpoints ---------------------------------------------------------------------------
    def _checkpoint(self, folder: Path, csv_rows: int, finished: bool) -> None:
        self.agent.save_artifacts(self.out)  # what the agent learnt beside its state (e.g. a refitted TDE)
        save_checkpoint(
            folder,
            self.loop.step,
            {
                "loop": vars(self.loop).copy(),
                "csv_rows": csv_rows,
                "finished": finished,
                "agent": self.agent.state_dict(),
                "env": env_state(self.env),
                "eval_env": None if self.eval_env is None else env_state(self.eval_env),
                "torch_rng": torch.get_rng_state(),
            },
        )

    def _restore(self, state: dict[str, Any]) -> None:
        vars(self.loop).update(state["loop"])  # in place: train() holds a reference
        self.agent.load_state_dict(state["agent"])
        load_env_state(self.env, state["env"])
        if state["eval_env"] is not None:
            self.eval_env = self.make()
            self.eval_env.reset(seed=0)  # builds it; the saved state replaces its RNGs
            load_env_state(self.eval_env, state["eval_env"])
        torch.set_rng_state(state["torch_rng"])


class SeedLoop:
    """One run's part of the training loop: its rollout, its rows and logs, its evaluations and
    checkpoints. :func:`train_together` drives one per run (a single run, or each seed of a pack)."""

    def __init__(self, run: Run, resume_state: dict[str, Any] | None, bar: Task) -> None:
        self.run, self.cfg, self.loop = run, run.cfg, run.loop
        self.ckpt_dir = run.out / "checkpoints"
        self.roll = Rollout(run.agent, run.env, explore=True, learn=True)
        if resume_state is None:
            self.roll.reset(seed=self.cfg.train.seed)
            self.metrics = MetricsCSV(run.out / "metrics.csv")
        else:
            run._restore(resume_state)
            self.roll.reset()
            self.metrics = MetricsCSV(run.out / "metrics.csv", keep_rows=resume_state["csv_rows"])
        self.tb = TensorBoard(run.out / "tb", purge_step=self.loop.step if resume_state else None)
        self.t_start = time.perf_counter() - self.loop.wall
        self.bar = bar
        self.last_return = "-"
        self.over = False  # reached its steps, or failed
        self.failed = False

    @property
    def running(self) -> bool:
        return not self.over and self.loop.step < self.cfg.train.steps

    def show(self) -> None:
        self.bar.update(self.loop.step, lambda t: f"{t.rate:.0f} steps/s, last return {self.last_return}")

    def env_step(self) -> bool:
        """Act and step the env (and, alone, learn); whether the episode ended."""
        return self.roll.step().done

    def after_step(self, done: bool) -> None:
        """The step's bookkeeping, once the agent has learnt from it: logs, and at an episode's end
        its row, a due evaluation and checkpoint, the next episode."""
        cfg, loop, run = self.cfg, self.loop, self.run
        loop.step += 1
        if loop.step % cfg.train.log_every == 0:
            self.show()
            self.tb.scalars(run.agent.stats(), loop.step)
            self.tb.scalars({"perf/steps_per_s": self.bar.rate}, loop.step)
        if not done:
            return
        ep_return, ep_len = self.roll.episode_return, self.roll.episode_length
        loop.wall = time.perf_counter() - self.t_start
        self.metrics.write(loop.step, loop.episode, ep_return, ep_len, "train", loop.wall)
        self.tb.scalars({"episode/return": ep_return, "episode/length": ep_len}, loop.step)
        self.last_return = f"{ep_return:.1f}"
        loop.episode += 1
        if 0 < loop.next_eval <= loop.step:
            run._evaluate_into(self.metrics, self.tb, self.t_start)
            loop.next_eval = (loop.step // cfg.train.eval_every + 1) * cfg.train.eval_every
        if loop.step >= loop.next_checkpoint and loop.step < cfg.train.steps:
            loop.next_checkpoint = (loop.step // cfg.train.checkpoint_every + 1) * cfg.train.checkpoint_every
            run._checkpoint(self.ckpt_dir, self.metrics.rows, finished=False)
        if loop.step >= cfg.train.steps:
            self.over = True  # no reset: the final checkpoint then also falls on an episode end
            return
        self.roll.reset()

    def finish(self) -> None:
        self.loop.wall = time.perf_counter() - self.t_start
        self.run._checkpoint(self.ckpt_dir, self.metrics.rows, finished=True)
        provenance.record(self.run.out, "end", step=self.loop.step, wall_s=round(self.loop.wall, 1))

    def close(self) -> None:
        if self.loop.step % self.cfg.train.log_every:
            self.show()  # the last, partial interval
        self.metrics.close()
        self.tb.close()


def train_together(runs: list[Run], resume_states: list[dict[str, Any] | None],
                   pack: Pack | None = None) -> None:
    """Train ``runs`` step by step side by side: each run's env step, then the ``pack``'s gradient
    steps (a pack whose seeds are the runs' agents; ``None``: each agent learns in its own step),
    then each run's bookkeeping. One run is the case of one.

    A run that fails (its env raises, its losses stop being finite) ends there, without a final
    checkpoint, and leaves the pack; the others go on. :class:`RunsFailed` then names them all."""
    configure_torch(runs[0].cfg)
    display = Display()
    loops: list[SeedLoop] = []
    failed: list[str] = []

    def fail(sl: SeedLoop, why: str) -> None:
        sl.over = sl.failed = True
        failed.append(f"{sl.run.out} failed at step {sl.loop.step}: {why}")
        say(failed[-1])
        if pack is not None:
            pack.drop(sl.run.agent)

    with contextlib.ExitStack() as bars:
        try:
            for run, state in zip(runs, resume_states, strict=True):
                name = "train" if len(runs) == 1 else f"train seed {run.cfg.train.seed}"
                completed = state["loop"]["step"] if state is not None else 0
                bar = bars.enter_context(display.task(name, run.cfg.train.steps, completed=completed))
                loops.append(SeedLoop(run, state, bar))
            _steps(loops, pack, fail)
            for sl in loops:
                if not sl.failed:
                    sl.finish()
        finally:
            for sl in loops:
                sl.close()
    if failed:
        raise RunsFailed("; ".join(failed))


def _steps(loops: list[SeedLoop], pack: Pack | None, fail: Callable[[SeedLoop, str], None]) -> None:
    """Step every live run until none is left: env steps, the pack's update, the bookkeeping."""
    while True:
        live = [sl for sl in loops if sl.running]
        if not live:
            return
        stepped = []
        for sl in live:
            try:
                stepped.append((sl, sl.env_step()))
            except Exception as e:  # the env, or a lone agent's update: this run's end, not the others'
                fail(sl, str(e) if isinstance(e, SeedFailed) else f"{type(e).__name__}: {e}")
        if pack is not None:
            for agent, why in pack.update():
                fail(next(sl for sl, _ in stepped if sl.run.agent is agent), why)
        for sl, done in stepped:
            if not sl.over:
                sl.after_step(done)


# -- entry points used by the CLI and the Python API ----------------------------------------------
def check_trainable(cfg: RunConfig, make: EnvFactory | None) -> None:
    """What training needs beyond a valid config: numerics this CPU really runs, a second env to
    evaluate on, an env that steps."""
    cfg.sac.check_trainable()
    if isinstance(make, SingleEnv):
        if cfg.train.eval_every > 0:
            raise UsageError(
                "evaluation during training needs a second env: pass a callable that makes the env"
                " (not an env instance), or set eval_every=0"
            )
    else:
        smoke_test(make or env_factory(cfg))


def start(cfg: RunConfig, out: Path, force: bool = False, make: EnvFactory | None = None) -> Path:
    """Start a new run in ``out``. Validates everything before writing anything."""
    check_folder(out, force)
    validate(cfg)
    check_trainable(cfg, make)
    run = Run(cfg, out, make)
    if holds_run(out):
        clear_run(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(dump_config(cfg))
    provenance.record(out, "start", run.numerics())
    run.agent.save_artifacts(out)
    return run.train()


def seed_folder(out: Path, seed: int) -> Path:
    """Where a pack trained into ``out`` keeps seed ``seed``'s run."""
    return out / f"seed-{seed}"


def pack_folders(out: Path) -> list[Path]:
    """The seeds' run folders of a pack trained into ``out`` (none if ``out`` is no pack's)."""
    if not out.is_dir() or (out / "config.toml").exists():
        return []
    return sorted((p for p in out.glob("seed-*") if (p / "config.toml").is_file()),
                  key=lambda p: int(p.name[5:]) if p.name[5:].isdigit() else -1)


def check_folder(out: Path, force: bool) -> None:
    """A folder a new run may be written into; one-line errors otherwise (nothing written)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    if holds_run(out) and not force:
        raise UsageError(f"{out} already holds a run; use --force to overwrite or --resume to go on")
    if out.is_dir() and not holds_run(out) and any(out.iterdir()):
        raise UsageError(f"{out} holds other files but no run; give a new or empty folder")


def clear_run(out: Path) -> None:
    """Remove a run's files from ``out`` (``--force``), keep anything else."""
    for name in (*RUN_FILES, "tb"):
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def check_pack_memory(agent: str, build: AgentBuild, seeds: int) -> None:
    """Refuse, in one line, a pack that would not fit in the memory this machine has free."""
    per_seed = PACK_MEMORY[agent](build)
    need, free = seeds * sum(per_seed.values()), hardware.available_memory()
    if free is not None and need > 0.9 * free:
        parts = ", ".join(f"{name} {fmt_bytes(v)}" for name, v in per_seed.items())
        raise UsageError(f"a pack of {seeds} {agent} seeds needs about {fmt_bytes(need)} ({parts} per"
                         f" seed) and {fmt_bytes(free)} is free: fewer --seeds, or a smaller"
                         " sac.buffer_size")


def fmt_bytes(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def start_pack(cfg: RunConfig, seeds: list[int], out: Path, force: bool = False,
               make: EnvFactory | None = None, folders: list[Path] | None = None) -> list[Path]:
    """Train one run per seed of ``seeds`` (the runs differ only in ``train.seed``) in this process,
    as one pack: seed ``s`` in ``out/seed-s`` (or in ``folders[k]``: a sweep names its own), each
    folder what ``start`` with that seed writes. Validates everything before writing anything."""
    if not seeds or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds needs distinct seeds, got {seeds}")
    if cfg.agent not in PACKS:
        raise UsageError(f"agent {cfg.agent!r} does not train in packs yet ({', '.join(PACKS)} do); train"
                         " its seeds one run each (nsrl sweep does)")
    for seed in seeds:
        check_seed(seed, "--seeds")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    if folders is None:
        if holds_run(out):
            raise UsageError(f"{out} holds a single run; a pack writes a folder per seed into a folder"
                             " of its own")
        folders = [seed_folder(out, s) for s in seeds]
    elif len(folders) != len(seeds):
        raise ValueError("a folder per seed")
    for folder in folders:
        check_folder(folder, force)
    configs = []
    for seed in seeds:
        c = copy.deepcopy(cfg)
        c.train.seed = seed
        validate(c)
        configs.append(c)
    check_trainable(cfg, make)
    if isinstance(make, SingleEnv):
        raise UsageError("a pack needs an env per seed: pass a callable that makes the env, not an"
                         " env instance")
    factory = make or env_factory(cfg)
    probe = factory()
    spec = SpaceSpec.from_env(probe)
    probe.close()
    build = AgentBuild.of(cfg.agent, spec, cfg, seeds[0], factory)
    check_pack_memory(cfg.agent, build, len(seeds))
    pack = make_pack(cfg.agent, build, seeds)
    runs = [Run(c, f, factory, agent=a) for c, f, a in zip(configs, folders, pack.agents, strict=True)]
    for run in runs:
        if holds_run(run.out):
            clear_run(run.out)
        run.out.mkdir(parents=True, exist_ok=True)
        (run.out / "config.toml").write_text(dump_config(run.cfg))
        provenance.record(run.out, "start", {**run.numerics(), "pack": seeds})
        run.agent.save_artifacts(run.out)
    train_together(runs, [None] * len(runs), pack)
    return folders


def resume(out: Path, make: EnvFactory | None = None, steps: int | None = None) -> Path:
    """Continue the run in ``out`` from its latest checkpoint (or from scratch if it has none).

    ``steps`` raises the run's step target, so a finished run can be extended; the extension
    starts with a fresh episode (the final checkpoint may fall mid-episode).
    """
    seeds = pack_folders(out)
    if seeds:  # a pack's folder: each seed goes on from its own latest checkpoint
        say(f"resuming the pack in {out}: {len(seeds)} seeds, one after another (a pack is not yet put"
            " together again from checkpoints its seeds took at different steps)")
        for folder in seeds:
            resume(folder, make, steps)
        return out
    cfg = load_run_config(out)
    if steps is not None:
        if steps < cfg.train.steps:
            raise UsageError(f"--steps {steps} is below the run's {cfg.train.steps}; it can only grow")
        cfg.train.steps = steps
    folder = RunFolder(out)
    if folder.kept_without_checkpoints():  # finished, its checkpoints deleted: nothing to go on from
        done = provenance.finished_step(out)
        if done is not None and done >= cfg.train.steps:
            say(f"{out} is already done ({done} of {cfg.train.steps} steps; its checkpoints are gone,"
                " so it cannot be extended)")
            return out
        raise UsageError(f"{out} finished at step {done} and its checkpoints are gone: it cannot be"
                         " extended (train a new run)")
    state = load_latest(out / "checkpoints")
    if state is not None and state["loop"]["step"] >= cfg.train.steps:
        say(f"{out} is already done ({state['loop']['step']} of {cfg.train.steps} steps); "
            "--steps N with a higher N extends it")
        return out  # nothing left to do
    check_trainable(cfg, make)
    run = Run(cfg, out, make, resuming=True)
    if steps is not None:
        (out / "config.toml").write_text(dump_config(cfg))
    provenance.record(out, "resume", run.numerics())
    if state is None:
        say(f"resuming {out}: no checkpoint yet, so from step 0 of {cfg.train.steps}")
    else:
        say(f"resuming {out} at step {state['loop']['step']} of {cfg.train.steps}")
    return run.train(resume_state=state)


def say(line: str) -> None:
    """A status line for the user (stderr, beside the progress display)."""
    print(line, file=sys.stderr, flush=True)


def load_run_config(out: Path) -> RunConfig:
    """The resolved config of the run in folder ``out``; one-line errors when there is none."""
    if not out.is_dir():
        raise UsageError(f"run folder {str(out)!r} not found")
    if not (out / "config.toml").is_file():
        raise UsageError(f"{out} holds no run (no config.toml)")
    return load_config(out / "config.toml", saved=True)


def load_trained(out: Path, make: EnvFactory | None = None) -> tuple[Run, dict[str, Any]]:
    """The run in ``out`` with its agent restored from the latest checkpoint."""
    cfg = load_run_config(out)
    run = Run(cfg, out, make, resuming=True)
    state = load_latest(out / "checkpoints")
    if state is None:
        raise UsageError(f"{out} has no checkpoint yet")
    run.agent.load_state_dict(state["agent"])
    return run, state
