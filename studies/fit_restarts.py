"""Why does a TDE fit fail now and then, and can a criterion without true values catch it? (issue 26)

For each fit seed: ``fit_tde`` with ``restarts = R`` (``--restarts``): the fit's own collection and
CycleGAN pairs, then the auto-encoder R times from fresh initialisations on the same pairs
(restart 0 is exactly one plain fit, ``nsrl tde fit --seed S --set fits=1``); or with ``fits = F``
(``--fits``): F independent whole fits (fit 0 is that plain fit of the seed), of which the fit
keeps the one its ``select`` ranks first on fresh tasks. Each candidate model is probed
against the true hidden values (linear and nearest-neighbour probes, two probe seeds), beside the
criteria the fit itself computes without true values (:func:`nsrl.tde.fit.restart_scores`, on
``check_tasks`` fresh fixed tasks of its own):

- ``v_task_share``: the fit report's share of ``v``'s spread the task explains;
- ``v_min_share``: that share along the weakest of ``v``'s leading axes (as many as there are
  hidden parameters): low where ``v`` folded two hidden directions onto one;
- ``v_linear``: how well a linear map of a task's mean ``v`` predicts that task's mean (normalised)
  transition, cross-fitted over tasks. Where the hidden value moves the transitions' means along a
  line (a current or a wind adds to the motion), a ``v`` that is linear in the value does this well
  and a bent ``v`` does not;
- ``consensus``: how well each restart's ``v`` predicts the other restarts' ``v`` linearly (mean R^2
  both ways), per transition, cross-fitted over tasks: restarts that hold the value linearly agree.

One JSON line per (fit seed, restart) in ``OUT/rows.jsonl`` (appended; a fit seed already there is
skipped, so a killed study goes on), ``OUT/summary.md``, and the models in ``--models DIR``.

    python studies/fit_restarts.py --env nsrl/Nav2D-v0 --fit-seeds 10 11 12 13 14 --restarts 3 \\
        --out results/studies/fit_restarts/nav2d_build --models runs/fit_restarts
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from scipy.stats import spearmanr

from nsrl.cli.args import key_values
from nsrl.envs import make_env
from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.experiments.provenance import git_sha
from nsrl.tde.config import TDEConfig
from nsrl.tde.fit import config_from_dict, fit_tde, restart_scores
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import probe


def fit_seed(seed: int, cfg: TDEConfig, args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every candidate of the fit of ``seed`` (``fit_tde`` with ``restarts`` or ``fits``), probed."""
    env = make_env(args.env, hidden=args.hidden or None)
    t0 = time.perf_counter()
    restarts: list[TDEModel] = []
    fits: list[TDEModel] = []
    model, report = fit_tde(env, replace(cfg, restarts=args.restarts, fits=args.fits), seed=seed,
                            progress=False, restart_models=restarts, fit_models=fits)
    fit_s = time.perf_counter() - t0
    if args.fits > 1:
        models, scores = fits, report["fits"]
    elif args.restarts > 1:
        models, scores = restarts, report["restarts"]
    else:  # one plain fit: its criteria on the check tasks a restart would be scored on
        models, scores = [model], restart_scores([model], env, cfg, seed)
    env.close()
    probe_env = make_env(args.env, hidden=args.hidden or None)
    models_dir = args.models or args.out / "models"
    models_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    kind = "restart" if args.restarts > 1 else "fit"
    for r, (model, score) in enumerate(zip(models, scores, strict=True)):
        model.save(models_dir / f"{args.env.replace('/', '_')}-s{seed}-{kind[0]}{r}.pt")
        probes = [probe(model, probe_env, tasks=args.probe_tasks, transitions=args.probe_transitions, seed=p)
                  for p in args.probe_seeds]
        rows.append({
            "env": args.env, "fit_seed": seed, kind: r, "fit_s": round(fit_s, 1),
            "probe_seeds": args.probe_seeds,
            **{k: [round(p[k], 4) for p in probes] for k in ("r2_v", "r2_v_knn", "r2_u", "r2_v_task_mean")},
            **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in score.items()}, "git": git_sha(),
        })
    probe_env.close()
    return rows


CRITERIA = ("v_min_share", "v_task_share", "v_linear", "consensus")


def summary(rows: list[dict[str, Any]]) -> str:
    kind = "fit" if "fit" in rows[0] else "restart"
    criteria = [c for c in CRITERIA if c in rows[0]]
    lines = [f"| fit seed | {kind} | r2_v (probe seeds) | r2_v_knn | r2_v task means | r2_u | "
             + " | ".join(criteria) + " |", "|---|---|---|---|---|---|" + "---|" * len(criteria)]
    for r in rows:
        lines.append(f"| {r['fit_seed']} | {r[kind]} | {', '.join(f'{x:.2f}' for x in r['r2_v'])} |"
                     f" {statistics.fmean(r['r2_v_knn']):.2f} | {statistics.fmean(r['r2_v_task_mean']):.2f} |"
                     f" {statistics.fmean(r['r2_u']):.2f} | "
                     + " | ".join(f"{r[c]:.3f}" for c in criteria) + " |")
    truth = [statistics.fmean(r["r2_v"]) for r in rows]
    lines.append("")
    lines.append(f"Spearman with the probe's r2_v over {len(rows)} models: " + ", ".join(
        f"{c} {spearmanr([r[c] for r in rows], truth).statistic:+.2f}" for c in criteria))
    seeds = sorted({r["fit_seed"] for r in rows})
    picked = {c: [] for c in criteria}
    default = []
    for s in seeds:
        group = [r for r in rows if r["fit_seed"] == s]
        default.append(statistics.fmean(group[0]["r2_v"]))
        for c in criteria:
            best = max(group, key=lambda r, c=c: r[c])
            picked[c].append(statistics.fmean(best["r2_v"]))
    lines.append("")
    lines.append(f"Per fit seed ({', '.join(map(str, seeds))}), the probe's r2_v of the {kind} each"
                 f" criterion picks ({kind} 0 = one plain fit):")
    lines.append("")
    lines.append("| pick | " + " | ".join(map(str, seeds)) + " | worst | mean |")
    lines.append("|---|" + "---|" * (len(seeds) + 2))
    for name, vals in ((f"{kind} 0", default), *picked.items()):
        lines.append(f"| {name} | " + " | ".join(f"{v:.2f}" for v in vals)
                     + f" | {min(vals):.2f} | {statistics.fmean(vals):.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = OneLineParser(prog="fit_restarts.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--hidden", action="append", metavar="NAME=LOW:HIGH")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="TDE fit settings")
    ap.add_argument("--fit-seeds", type=int, nargs="+", required=True)
    ap.add_argument("--restarts", type=int, default=1, help="auto-encoder restarts on one fit's pairs")
    ap.add_argument("--fits", type=int, default=1, help="independent whole fits (fits > 1: the fit keeps"
                    " the one its select ranks first)")
    ap.add_argument("--probe-seeds", type=int, nargs="+", default=[17, 23])
    ap.add_argument("--probe-tasks", type=int, default=200)
    ap.add_argument("--probe-transitions", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True, help="a folder: rows.jsonl (appended), summary.md")
    ap.add_argument("--models", type=Path, help="where the models go (default OUT/models; megabytes each)")
    args = ap.parse_args()
    if args.threads < 1 or min(args.restarts, args.fits) < 1 or (args.restarts > 1 and args.fits > 1):
        ap.error("give --restarts R or --fits F (not both above 1; both 1 probes plain fits), --threads >= 1")
    if any(x < 0 for x in [*args.fit_seeds, *args.probe_seeds]):
        ap.error("--fit-seeds and --probe-seeds must be >= 0")
    try:
        sets = {**key_values(args.set, "--set"), "restarts": args.restarts, "fits": args.fits}
        cfg = config_from_dict(sets)
        make_env(args.env, hidden=args.hidden or None).close()
    except UsageError as e:
        ap.error(str(e))
    if not cfg.cyclegan and args.restarts > 1:
        ap.error("this study restarts the auto-encoder on CycleGAN pairs; keep cyclegan = true")
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "rows.jsonl"
    text = path.read_text() if path.is_file() else ""
    rows = [json.loads(line) for line in text.splitlines() if line.strip()]
    for seed in args.fit_seeds:
        if any(r["fit_seed"] == seed for r in rows):
            continue
        new = fit_seed(seed, cfg, args)
        with open(path, "a") as f:
            for row in new:
                f.write(json.dumps(row) + "\n")
        rows += new
        print(f"fit seed {seed}: r2_v per restart "
              f"{[round(statistics.fmean(r['r2_v']), 3) for r in new]}", flush=True)
    rows = [r for r in rows if r["fit_seed"] in args.fit_seeds]
    text = summary(rows)
    (args.out / "summary.md").write_text(
        f"# {args.env}: TDE fits, {args.restarts} auto-encoder restarts, {args.fits} independent fits\n\n"
        f"`python studies/fit_restarts.py --env {args.env} --fit-seeds {' '.join(map(str, args.fit_seeds))}"
        f" --restarts {args.restarts} --fits {args.fits} {' '.join('--set ' + x for x in args.set or [])}`,"
        f" git {git_sha()}\n\n{text}\n")
    print(text)


if __name__ == "__main__":
    run_script("fit_restarts.py", main)
