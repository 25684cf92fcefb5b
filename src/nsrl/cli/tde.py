"""``nsrl tde fit`` and ``nsrl tde probe``: added to the main parser by :func:`add_tde_commands`."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from nsrl.cli.args import key_values
from nsrl.errors import UsageError
from nsrl.tde.config import TDEConfig


def _add_env_flags(p: argparse.ArgumentParser, env_required: bool = True) -> None:
    p.add_argument("--env", required=env_required, help="nsrl env id (see `nsrl envs`) or any gymnasium id")
    p.add_argument("--hidden", action="append", metavar="NAME=LOW:HIGH",
                   help="a hidden parameter to vary (repeatable; an nsrl env's defaults if omitted)")
    p.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE", help="base env keyword (repeatable)")
    p.add_argument("--seed", type=int, help="seed (default 0; for --run, the run's evaluation seed)")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own choice)")


def add_tde_commands(subparsers: Any) -> None:
    """Add ``tde fit`` and ``tde probe`` to the top-level ``subparsers`` (an argparse action)."""
    tde = subparsers.add_parser("tde", help="task decomposition embedding (paper, Algorithm 1)")
    sub = tde.add_subparsers(dest="tde_command", required=True, parser_class=type(tde))

    f = sub.add_parser("fit", help="fit TDE on fixed tasks of an env and write the model file")
    _add_env_flags(f)
    f.add_argument("--tasks", type=int, help=f"N fixed tasks (default {TDEConfig.tasks})")
    f.add_argument("--transitions", type=int,
                   help=f"M random-policy transitions per task (default {TDEConfig.transitions})")
    f.add_argument("--out", type=Path, required=True, help="model file to write (.pt)")
    f.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    f.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="any TDEConfig field, e.g. u_dim=32 or ae_layers=[128,128] (repeatable)")
    f.add_argument("--report", type=Path, help="also write the fit report (losses per phase) as JSON")

    p = sub.add_parser("probe", help="linear-probe R^2 of the hidden parameter from v (and u)")
    p.add_argument("model", type=Path, nargs="?",
                   help="a model file written by `nsrl tde fit` (scored on fresh random-policy tasks)")
    p.add_argument("--run", type=Path, metavar="DIR",
                   help="instead: a trained TDE agent's run, scored along its own deterministic episodes")
    _add_env_flags(p, env_required=False)
    p.add_argument("--tasks", type=int, help="fresh fixed tasks, scored by cross-fitting (default 200)")
    p.add_argument("--transitions", type=int, help="random-policy transitions per task (default 100)")
    p.add_argument("--folds", type=int, help="cross-fitting folds of whole tasks (default 5)")
    p.add_argument("--filter-window", type=int,
                   help="also score the mean v over this many recent transitions (r2_v_filtered);"
                        " with --run, default: the run's tde.filter_window")
    p.add_argument("--filter-reset-z", type=float,
                   help="the filter restarts when a new v is this many within-task deviations off"
                        " (default 3; with --run, the run's tde.filter_reset_z)")
    p.add_argument("--changing-steps", type=int,
                   help="also score v along this many random-policy steps of the moving process")
    p.add_argument("--dynamics", help="the moving process for --changing-steps: low|high or a number")
    p.add_argument("--uncertainty", help="the moving process for --changing-steps: low|mid|high or a number")
    p.add_argument("--episodes", type=int, help="with --run: episodes, even fit, odd score (default 100)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _make_env(a: argparse.Namespace) -> Any:
    from nsrl.envs import make_env

    process = {k: getattr(a, k) for k in ("dynamics", "uncertainty") if getattr(a, k, None) is not None}
    return make_env(a.env, hidden=a.hidden or None, env_kwargs=key_values(a.env_kwarg, "--env-kwarg"),
                    **process)


def _seed(a: argparse.Namespace) -> int:
    from nsrl.experiments.runner import check_seed

    return 0 if a.seed is None else check_seed(a.seed)


def _set_threads(a: argparse.Namespace) -> None:
    if a.threads is not None:
        if a.threads < 1:
            raise UsageError(f"--threads must be >= 1, got {a.threads}")
        import torch

        torch.set_num_threads(a.threads)


def cmd_fit(a: argparse.Namespace) -> int:
    from nsrl.tde.fit import config_from_dict, fit_tde

    if a.out.exists() and not a.force:
        raise UsageError(f"{str(a.out)!r} exists; pass --force to overwrite it")
    if a.out.exists() and a.out.is_dir():
        raise UsageError(f"--out {str(a.out)!r} is a folder, not a file")
    values = key_values(a.set, "--set")
    for flag in ("tasks", "transitions"):
        if getattr(a, flag) is not None:
            values[flag] = getattr(a, flag)
    cfg = config_from_dict(values)
    _set_threads(a)
    env = _make_env(a)
    t0 = time.perf_counter()
    model, report = fit_tde(env, cfg, seed=_seed(a))
    report["wall_s"] = time.perf_counter() - t0
    model.save(a.out, extra={"fit_config": report["config"], "env": a.env, "hidden": a.hidden,
                             "env_kwargs": key_values(a.env_kwarg, "--env-kwarg"), "seed": _seed(a),
                             "env_steps": report["env_steps"]})
    if a.report is not None:
        a.report.parent.mkdir(parents=True, exist_ok=True)
        a.report.write_text(json.dumps(report, indent=2))
    _print_fit_summary(report, a.out)
    return 0


def _print_fit_summary(report: dict[str, Any], out: Path) -> None:
    secs = report["seconds"]
    print(f"tde fit: {report['env_steps']} env steps, {len(report['pairs'])} task pairs,"
          f" {report['wall_s']:.1f}s (" + ", ".join(f"{k} {v:.1f}s" for k, v in secs.items()) + ")")
    for phase in ("gan", "ae"):
        final = {k.split("/", 1)[1]: v[-1] for k, v in report["losses"].items()
                 if k.startswith(phase + "/") and v and not k.endswith("/pair")}
        if final:
            print(f"  final {phase} losses: " + ", ".join(f"{k} {v:.4f}" for k, v in final.items()))
    print_fit_quality(report["quality"])
    if "restarts" in report:
        select = report["config"]["select"]
        print(f"  {len(report['restarts'])} auto-encoder restarts, kept restart {report['restart']}"
              f" by {select}: "
              + "; ".join(f"{k}: " + ", ".join(f"{s[k]:.3f}" for s in report["restarts"])
                          for k in ("v_linear", "consensus", "v_task_share", "v_min_share")))
    if "fits" in report:
        select = report["config"]["select"]
        print(f"  {len(report['fits'])} independent fits, kept fit {report['fit']} by {select} on"
              " fresh tasks: "
              + ", ".join(f"{f[select]:.3f}" for f in report["fits"]))
    print(f"wrote {out}")


#: Below this ``v_task_share`` a fit's ``v`` hardly tells its own tasks apart (docs/tde.md: every
#: fit that read the hidden value scored 0.79 or more, every failed one 0.29 or less).
FAILED_FIT_SHARE = 0.5


def print_fit_quality(q: dict[str, Any]) -> None:
    print(f"  fit quality (its own {q['tasks']} tasks, no true values): v_task_share {q['v_task_share']:.3f}"
          f" (share of v's spread the task explains), u_task_share {q['u_task_share']:.3f};"
          f" reconstruction ae {q['ae']:.3f}, recon {q['recon']:.3f}, swap {q['swap']:.3f}")
    if q["v_task_share"] < FAILED_FIT_SHARE:
        print(f"  warning: v_task_share is below {FAILED_FIT_SHARE}: v hardly tells the fit's own tasks"
              " apart, so this fit most likely failed (docs/tde.md, 'The fit report')")


def cmd_probe(a: argparse.Namespace) -> int:
    if a.run is not None:
        return _probe_run(a)
    from nsrl.tde.data import space_dims
    from nsrl.tde.networks import TDEModel
    from nsrl.tde.probe import probe

    if a.model is None or a.env is None:
        raise UsageError("tde probe needs a model file and --env ID, or --run DIR")
    if a.episodes is not None:
        raise UsageError("--episodes is for tde probe --run (a model file is probed on fixed tasks)")
    _check_filter(a)
    if a.changing_steps is not None and a.changing_steps < 0:
        raise UsageError(f"--changing-steps must be >= 0, got {a.changing_steps}")
    _set_threads(a)
    env = _make_env(a)
    obs_dim, act_dim, _ = space_dims(env)
    model = TDEModel.load(a.model, obs_dim=obs_dim, act_dim=act_dim)
    given = {k: getattr(a, k) for k in ("tasks", "transitions", "folds", "changing_steps",
                                         "filter_window", "filter_reset_z") if getattr(a, k) is not None}
    result = probe(model, env, seed=_seed(a), **given)
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        per = ", ".join(f"{k} {v:.3f}" for k, v in result["r2_v_per_dim"].items())
        lo, hi = result["r2_v_ci95"]
        print(f"r2_v {result['r2_v']:.3f} [95% {lo:.3f}, {hi:.3f}] ({per}); r2_u {result['r2_u']:.3f};"
              f" r2_v_task_mean {result['r2_v_task_mean']:.3f}"
              f" [{result['tasks']} tasks x {result['transitions']} transitions, {result['folds']} folds]")
        print(f"the state alone: r2_s {result['r2_s']:.3f};"
              f" u beyond it: r2_u_beyond_s {result['r2_u_beyond_s']:.3f}")
        for key in ("r2_v_filtered", "r2_v_changing", "r2_v_filtered_changing"):
            if key in result:
                print(f"{key} {result[key]:.3f}")
    return 0


def _check_filter(a: argparse.Namespace) -> None:
    from nsrl.tde.filter import VFilter

    VFilter(1 if a.filter_window is None else a.filter_window,
            0.0 if a.filter_reset_z is None else a.filter_reset_z)  # one-line errors for bad values


def _probe_run(a: argparse.Namespace) -> int:
    from nsrl.experiments.probes import onpolicy_probe

    given = [f for f, v in (("a model file", a.model), ("--env", a.env), ("--hidden", a.hidden),
                            ("--env-kwarg", a.env_kwarg), ("--dynamics", a.dynamics),
                            ("--uncertainty", a.uncertainty)) if v]
    if given:
        raise UsageError(f"tde probe --run uses the run's own TDE and env; drop {given[0]}")
    fixed = [f"--{k.replace('_', '-')}" for k in ("tasks", "transitions", "folds", "changing_steps")
             if getattr(a, k) is not None]
    if fixed:
        raise UsageError(f"{fixed[0]} is for probing a model file on fixed tasks, not for --run")
    _check_filter(a)
    _seed(a)  # checks it
    _set_threads(a)
    result = onpolicy_probe(a.run, 100 if a.episodes is None else a.episodes, a.seed,
                            filter_window=a.filter_window,
                            filter_reset_z=a.filter_reset_z)
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        per = ", ".join(f"{k} {v:.3f}" for k, v in result["r2_v_per_dim"].items())
        print(f"r2_v {result['r2_v']:.3f} ({per}); r2_u {result['r2_u']:.3f}; the state alone"
              f" {result['r2_s']:.3f}, u beyond it {result['r2_u_beyond_s']:.3f}"
              f" [{result['episodes']} episodes, {result['transitions']} transitions of the agent's own]")
    return 0


TDE_COMMANDS = {"fit": cmd_fit, "probe": cmd_probe}


def run_tde_command(args: argparse.Namespace) -> int:
    """Run the ``tde`` subcommand parsed into ``args``; returns the exit status."""
    return TDE_COMMANDS[args.tde_command](args)
