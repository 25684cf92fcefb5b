"""The ``nsrl`` command line. Every user error is one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nsrl.cli.args import key_value, parse_seeds
from nsrl.errors import OneLineParser, RunsFailed, UsageError


def _task(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"bad --task {text!r}: expected comma-separated numbers, e.g. 0.5,-0.2") from None


def _echo() -> Any:
    """Print lines to the stdout of now (a sweep's threads may redirect it later)."""
    out = sys.stdout
    return lambda line: print(line, file=out, flush=True)


def build_parser() -> argparse.ArgumentParser:
    from nsrl.agents import AGENTS  # the registry: an agent registered anywhere is listed
    p = OneLineParser(prog="nsrl", description="RL in non-stationary environments (TDE + OGD and baselines)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    t = sub.add_parser("train", help="train one run (or --resume one)")
    t.add_argument("--env", help="nsrl env id (see `nsrl envs`) or any gymnasium id")
    t.add_argument("--agent", help=" | ".join(AGENTS))
    t.add_argument("--steps", type=int, help="env steps of training (with --resume: a new, higher target)")
    t.add_argument("--seed", type=int)
    t.add_argument("--seeds", metavar="100-109|1,4,7",
                   help="train one run per seed in this process, as one pack (sac, oracle, the TDE"
                        " agents); --out then holds a folder per seed, seed-N")
    t.add_argument("--out", type=Path, help="run folder to create")
    t.add_argument("--dynamics", help="task dynamics: low|high or a change probability")
    t.add_argument("--uncertainty", help="task uncertainty: low|mid|high or an autocorrelation")
    t.add_argument("--hidden", action="append", metavar="NAME=LOW:HIGH",
                   help="a hidden parameter to vary (repeatable)")
    t.add_argument("--task", type=str, metavar="V1,V2,..", help="fix the hidden parameter (a fixed task)")
    t.add_argument("--reset-each-episode", action="store_true", default=None,
                   help="redraw the hidden value at every reset")
    t.add_argument("--change-at", choices=("step", "episode"),
                   help="when the hidden value may change: after every step (default) or only at resets")
    t.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE", help="base env keyword")
    t.add_argument("--config", type=Path, help="TOML file of settings (flags override it)")
    t.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="any config value, e.g. sac.batch_size=128 (repeatable)")
    t.add_argument("--checkpoint-every", type=int)
    t.add_argument("--eval-every", type=int)
    t.add_argument("--eval-episodes", type=int)
    t.add_argument("--threads", type=int)
    t.add_argument("--device", help="cpu (default) or cuda[:N] where torch has one (sac, oracle)")
    t.add_argument("--tde", type=Path, metavar="FILE",
                   help="reuse a TDE fitted by `nsrl tde fit` (agents tde-ogd, tde, te-ogd)")
    t.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    t.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR")

    e = sub.add_parser("eval", help="evaluate a run's latest checkpoint (JSON on stdout)")
    e.add_argument("run", type=Path, nargs="?", help="a run folder")
    e.add_argument("--episodes", type=int, default=10)
    e.add_argument("--seed", type=int, help="the first reset's seed (default: the run's evaluation seed)")
    e.add_argument("--by-hidden", action="store_true",
                   help="also the mean return per bin of each hidden parameter's range")
    e.add_argument("--bins", type=int, default=4, help="bins per hidden parameter for --by-hidden")
    e.add_argument("--zero-action", action="store_true",
                   help="play the all-zero action on the run's env (or --config's) instead of a checkpoint")
    e.add_argument("--config", type=Path, help="with --zero-action and no run: the env of this config file")

    sub.add_parser("envs", help="list nsrl envs and their hidden parameters")

    from nsrl.cli.tde import add_tde_commands

    add_tde_commands(sub)

    sw = sub.add_parser("sweep", help="a grid of runs from a sweep file, resumable")
    sw.add_argument("file", type=Path, help="a run config plus a [grid] table of dotted paths and lists")
    sw.add_argument("--out", type=Path, required=True, help="the folder of the sweep's runs")
    sw.add_argument("--backend", default="local", help="local (a process pool) or ray (Ray tasks)")
    sw.add_argument("--workers", type=int, help="runs at a time (default: one per core)")
    sw.add_argument("--address", help="a Ray cluster's address (--backend ray)")
    sw.add_argument("--pack", type=int, default=1, metavar="K",
                    help="train new runs that differ only in their seed K to a process, as one pack"
                         " (agents that pack: see nsrl train --seeds; default 1, docs/runs.md)")

    ag = sub.add_parser("aggregate", help="scores per group of runs with 95%% intervals; a tidy CSV")
    ag.add_argument("dir", type=Path, nargs="+",
                    help="folders holding run folders (at any depth; links to folders are followed)")
    ag.add_argument("--window", metavar="LO:HI", help="score steps in (LO, HI] (default: the last third)")
    ag.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ag.add_argument("--paired", metavar="A:B", action="append",
                    help="per-seed differences of agent B over agent A; KEY=A:B: of the runs whose"
                         " KEY is B over those whose KEY is A, e.g. tde.paper=false:true (repeat it"
                         " for more pairs)")
    ag.add_argument("--csv", type=Path, help="the tidy CSV (default: the first DIR's aggregate.csv)")
    ag.add_argument("--seeds", metavar="100-109|1,4,7", help="only the runs of these seeds")
    ag.add_argument("--paired-table", action="store_true",
                    help="print the --paired differences as markdown tables (a row per cell, with"
                         " a verdict from the paired interval) instead of the groups")

    rp = sub.add_parser("reproduce", help="the paper's figures 3, 4, 5, 7, 8: runs, PNG, CSV and claims")
    rp.add_argument("figures", nargs="+", metavar="FIGURE", help="fig3, fig4, fig5, fig7, fig8 or all")
    rp.add_argument("--budget", required=True, help="smoke (minutes), small (hours on 2 cores) or full")
    rp.add_argument("--out", type=Path, help="the folder of the figures and their runs (--dry-run: optional)")
    rp.add_argument("--backend", default="local", help="local (a process pool) or ray (Ray tasks)")
    rp.add_argument("--workers", type=int, help="runs at a time (default: one per core)")
    rp.add_argument("--address", help="a Ray cluster's address (--backend ray)")
    rp.add_argument("--pack", type=int, default=1, metavar="K", help="as nsrl sweep --pack")
    rp.add_argument("--configs", type=Path, help="a folder of sweep files in place of configs/paper")
    rp.add_argument("--agents", metavar="A,B", help="train only these agents' runs now (e.g. sac,oracle:"
                    " the bounds first); the figures are written once all their runs are done")
    rp.add_argument("--dry-run", action="store_true", help="say what would run, run and write nothing")

    pl = sub.add_parser("plot", help="learning curves of runs")
    pl.add_argument("runs", type=Path, nargs="+")
    pl.add_argument("--out", type=Path, required=True)
    pl.add_argument("--title")
    pl.add_argument("--phase", choices=["train", "eval"], default="train")
    return p


def _train_config(a: argparse.Namespace) -> Any:
    from nsrl.experiments.config import RunConfig, from_dict, load_config, set_dotted, to_dict

    cfg = load_config(a.config) if a.config else RunConfig()
    data = to_dict(cfg)
    flags = {
        ("agent",): a.agent,
        ("env", "id"): a.env,
        ("env", "dynamics"): a.dynamics,
        ("env", "uncertainty"): a.uncertainty,
        ("env", "hidden"): a.hidden,
        ("env", "task"): _task(a.task) if a.task else None,
        ("env", "reset_each_episode"): a.reset_each_episode,
        ("env", "change_at"): a.change_at,
        ("train", "steps"): a.steps,
        ("train", "seed"): a.seed,
        ("train", "checkpoint_every"): a.checkpoint_every,
        ("train", "eval_every"): a.eval_every,
        ("train", "eval_episodes"): a.eval_episodes,
        ("train", "threads"): a.threads,
        ("train", "device"): a.device,
        ("tde", "file"): str(a.tde) if a.tde else None,
    }
    for path, value in flags.items():
        if value is not None:
            node = data
            for k in path[:-1]:
                node = node.setdefault(k, {})
            node[path[-1]] = value
    for kv in a.env_kwarg or []:
        key, value = key_value(kv, "--env-kwarg")
        data["env"].setdefault("kwargs", {})[key] = value
    for kv in a.set or []:
        key, value = key_value(kv, "--set")
        set_dotted(data, key, value, f"--set {kv!r}")
    cfg = from_dict(RunConfig, data)
    _refuse_process_flags_without_hidden(a, cfg)
    return cfg


def _refuse_process_flags_without_hidden(a: argparse.Namespace, cfg: Any) -> None:
    """On a gymnasium env with nothing named to vary, the hidden process's flags mean nothing."""
    from nsrl.envs.registration import NSRL_ENVS

    if cfg.env.id in NSRL_ENVS or cfg.env.hidden:
        return
    given = [flag for flag, value in (("--dynamics", a.dynamics), ("--uncertainty", a.uncertainty),
                                      ("--task", a.task), ("--reset-each-episode", a.reset_each_episode),
                                      ("--change-at", a.change_at))
             if value is not None]
    if given:
        raise UsageError(f"{cfg.env.id} has no hidden parameter for {given[0]} to move; name one with"
                         " --hidden NAME=LOW:HIGH")


def cmd_train(a: argparse.Namespace) -> int:
    from nsrl.experiments import runner

    if a.resume is not None:
        given = [f for f in ("env", "agent", "seed", "seeds", "out", "config", "tde") if getattr(a, f)]
        if given:
            raise UsageError(f"--resume takes the run's own config; drop --{given[0]}")
        out = runner.resume(a.resume, steps=a.steps)
    elif a.seeds is not None:
        if a.seed is not None:
            raise UsageError("give --seed or --seeds, not both")
        if a.out is None:
            raise UsageError("train --seeds needs --out DIR (a folder per seed goes into it)")
        seeds = parse_seeds(a.seeds)
        cfg = _train_config(a)
        folders = runner.start_pack(cfg, seeds, a.out, force=a.force)
        print(f"run folders: {', '.join(map(str, folders))}")
        return 0
    else:
        if a.out is None:
            raise UsageError("train needs --out DIR (or --resume DIR)")
        cfg = _train_config(a)
        if a.tde is not None and "tde" not in cfg.agent_sections():
            from nsrl.agents import AGENT_SECTIONS

            tde_agents = [name for name, sections in AGENT_SECTIONS.items() if "tde" in sections]
            raise UsageError(f"--tde is for the agents {', '.join(tde_agents)}, not {cfg.agent!r}")
        out = runner.start(cfg, a.out, force=a.force)
    print(f"run folder: {out}")
    return 0


def cmd_eval(a: argparse.Namespace) -> int:
    from nsrl.experiments.config import load_config
    from nsrl.experiments.evaluation import eval_run, eval_zero_action

    if a.config is not None and not a.zero_action:
        raise UsageError("eval --config is for --zero-action (a run's own config is in its folder)")
    if (a.run is None) == (a.config is None):
        raise UsageError("eval needs a run folder, or --zero-action --config FILE (not both)")
    opts = {"by_hidden": a.by_hidden, "bins": a.bins}
    if a.run is None:
        result = {"config": str(a.config),
                  **eval_zero_action(load_config(a.config), a.episodes, a.seed, **opts)}
    else:
        result = eval_run(a.run, a.episodes, a.seed, zero_action=a.zero_action, **opts)
    print(json.dumps(result, indent=2))
    return 0


def cmd_envs(a: argparse.Namespace) -> int:
    from nsrl.envs.hidden import DYNAMICS_PRESETS, UNCERTAINTY_PRESETS
    from nsrl.envs.registration import NSRL_ENVS

    for env in NSRL_ENVS.values():
        cls = env.load()
        print(f"{env.id}  {env.description}")
        for name, (low, high) in cls.HIDDEN_PARAMS.items():
            mark = "*" if name in cls.DEFAULT_HIDDEN else " "
            print(f"   {mark} {name} = {low:g}:{high:g}")
    print("(* = varied by default; any gymnasium id works too: stationary as it is, non-stationary"
          " with --hidden NAME=LOW:HIGH)")
    print(f"--dynamics presets (change probability): {DYNAMICS_PRESETS}")
    print(f"--uncertainty presets (autocorrelation): {UNCERTAINTY_PRESETS}")
    print("--change-at step|episode: the hidden value may change after every step (default) or only"
          " at resets (constant within an episode)")
    return 0


def cmd_sweep(a: argparse.Namespace) -> int:
    from nsrl.experiments.sweep import sweep

    result = sweep(a.file, a.out, backend=a.backend, workers=a.workers, address=a.address,
                   echo=_echo(), live=sys.stdout.isatty(), pack=a.pack)
    return 1 if result["failed"] else 0


def cmd_aggregate(a: argparse.Namespace) -> int:
    from nsrl.experiments.aggregate import (
        aggregate,
        format_paired_tables,
        format_table,
        parse_pair,
        parse_window,
        write_tidy_csv,
    )

    paired = [parse_pair(text) for text in a.paired or []]
    if a.paired_table and not paired:
        raise UsageError("--paired-table prints the --paired differences: give --paired A:B too")
    if a.paired_table and a.json:
        raise UsageError("give --json or --paired-table, not both")
    seeds = None if a.seeds is None else parse_seeds(a.seeds)
    result = aggregate(a.dir, parse_window(a.window), paired or None, seeds=seeds)
    csv_path = write_tidy_csv(result, a.csv or a.dir[0] / "aggregate.csv")
    result.pop("_runs")
    if a.json:
        print(json.dumps(result, indent=2))
    elif a.paired_table:
        print(format_paired_tables(result))
    else:
        print(format_table(result))
    print(f"tidy CSV: {csv_path}", file=sys.stderr)
    return 0


def cmd_reproduce(a: argparse.Namespace) -> int:
    from nsrl.experiments.provenance import portable_argv
    from nsrl.experiments.reproduce import CONFIG_DIR, describe, reproduce

    agents = None if a.agents is None else [x for x in a.agents.split(",") if x]
    if a.dry_run:  # without --out, as if into a new folder
        print("\n".join(describe(a.figures, a.budget, a.out or Path("OUT"), a.configs or CONFIG_DIR,
                                  agents)))
        return 0
    if a.out is None:
        raise UsageError("reproduce needs --out DIR (or --dry-run)")
    result = reproduce(a.figures, a.budget, a.out, backend=a.backend, workers=a.workers, address=a.address,
                       pack=a.pack, agents=agents,
                       config_dir=a.configs or CONFIG_DIR, echo=_echo(),
                       live=sys.stdout.isatty(), command=shlex.join(portable_argv(["nsrl", *a.argv])))
    return 1 if result["failed"] else 0


def cmd_plot(a: argparse.Namespace) -> int:
    from nsrl.experiments.figures import plot_runs

    out = plot_runs(a.runs, a.out, title=a.title, phase=a.phase)
    print(f"wrote {out}")
    return 0


def cmd_tde(a: argparse.Namespace) -> int:
    from nsrl.cli.tde import run_tde_command

    return run_tde_command(a)


COMMANDS = {"train": cmd_train, "eval": cmd_eval, "envs": cmd_envs, "plot": cmd_plot, "tde": cmd_tde,
            "aggregate": cmd_aggregate, "sweep": cmd_sweep, "reproduce": cmd_reproduce}


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # as called, for provenance
        code = COMMANDS[args.command](args)
        sys.stdout.flush()  # here, so that a reader gone before the last write is caught below
        return code
    except UsageError as e:
        print(f"nsrl: error: {e}", file=sys.stderr)
        return 2
    except RunsFailed as e:  # each failure was said as it happened; this line sums them up
        print(f"nsrl: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("nsrl: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (nsrl aggregate ... | head): end quietly, as cat does
        with contextlib.suppress(OSError, ValueError):  # what stdout still buffers would raise at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a tool ended by it


if __name__ == "__main__":
    sys.exit(main())
