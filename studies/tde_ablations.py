"""What each of TDE's choices buys: fit a TDE per variant of ``TDEConfig`` and probe it.

Every variant is the default fit (today two fits of 16 tasks x 2000 random-policy transitions; the
committed results ran at the former defaults, one fit of 8 tasks collected one at a time with 4000
auto-encoder steps: ``--set tasks=8 --set fits=1 --set task_switch_prob=0 --set ae_steps=4000``) with
one field changed, fitted once per fit seed (``--seeds``); each fitted model is scored by ``nsrl tde
probe``'s linear probe under several probe seeds (``--probe-seeds``), so the spread of the probe
itself and of the fit show beside the effect of the change. Results are appended to ``--out``
(JSON lines) and a (variant, fit seed) already there is skipped, so an interrupted study resumes
where it stopped; ``--save-models DIR`` keeps every fitted model for later probes.

    OMP_NUM_THREADS=1 .venv/bin/python studies/tde_ablations.py \
        --out results/studies/tde_ablations/nav2d.jsonl
    .venv/bin/python studies/tde_ablations.py --variants baseline --seeds 0 1 2 --out x.jsonl
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import torch

from nsrl.cli.args import key_values
from nsrl.envs import make_env
from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.tde.fit import config_from_dict, fit_tde
from nsrl.tde.probe import probe

#: name -> TDEConfig fields changed from the defaults ("baseline" changes nothing).
VARIANTS: dict[str, dict[str, Any]] = {
    "baseline": {},
    "w_sim=0": {"w_sim": 0.0},
    "cyclegan=false": {"cyclegan": False},
    "gen_keeps_sa=false": {"gen_keeps_sa": False},
    "split_encoder=false": {"split_encoder": False},
    "delta_next=false": {"delta_next": False},
    "w_var=0": {"w_var": 0.0},
    "w_swap=0": {"w_swap": 0.0},
    "u_dim=16": {"u_dim": 16},
    "u_dim=44": {"u_dim": 44},
    "ae_steps=8000": {"ae_steps": 8000},
    "ae_lr=3e-3": {"ae_lr": 3e-3},
    "switch": {"task_switch_prob": 0.1},
    "switch+ae_steps=8000": {"task_switch_prob": 0.1, "ae_steps": 8000},
    "stratified": {"task_sampling": "stratified"},
}


def run_variant(name: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    cfg = config_from_dict({**VARIANTS[name], **key_values(args.set, "--set")})
    env = make_env(args.env, hidden=args.hidden or None)
    t0 = time.perf_counter()
    model, report = fit_tde(env, cfg, seed=seed, progress=False)
    fit_s = time.perf_counter() - t0
    if args.save_models is not None:
        args.save_models.mkdir(parents=True, exist_ok=True)
        model.save(args.save_models / f"{args.env.replace('/', '_')}-{name}-s{seed}.pt")
    probe_env = make_env(args.env, hidden=args.hidden or None, dynamics=args.dynamics,
                         uncertainty=args.uncertainty)
    probes = [probe(model, probe_env, tasks=args.probe_tasks, transitions=args.probe_transitions, seed=p,
                    changing_steps=args.changing_steps) for p in args.probe_seeds]
    env.close()
    probe_env.close()
    changing = {}
    if args.changing_steps:
        changing = {"changing": {"steps": args.changing_steps, "dynamics": args.dynamics,
                                 "uncertainty": args.uncertainty},
                    "r2_v_changing": [round(p["r2_v_changing"], 4) for p in probes]}
    return {
        "variant": name, "env": args.env, "hidden": args.hidden, "fit_seed": seed,
        "fit_s": round(fit_s, 1), "env_steps": report["env_steps"], "probe_tasks": args.probe_tasks,
        "probe_transitions": args.probe_transitions, "probe_seeds": args.probe_seeds,
        **{k: [round(p[k], 4) for p in probes]
           for k in ("r2_v", "r2_v_knn", "r2_u", "r2_v_task_mean", "r2_u_beyond_s")},
        "r2_v_ci95": [[round(x, 4) for x in p["r2_v_ci95"]] for p in probes],
        "quality": {k: round(v, 4) for k, v in report["quality"].items()}, **changing,
    }


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| variant | fit seed | r2_v per probe seed | mean | r2_u mean | r2_v of task means, mean"
             " | r2_v_changing, mean | v_task_share | fit s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v = ", ".join(f"{x:.2f}" for x in r["r2_v"])
        changing = f"{statistics.fmean(r['r2_v_changing']):.2f}" if "r2_v_changing" in r else "-"
        share = f"{r['quality']['v_task_share']:.2f}" if "quality" in r else "-"
        lines.append(f"| {r['variant']} | {r['fit_seed']} | {v} | {statistics.fmean(r['r2_v']):.2f} |"
                     f" {statistics.fmean(r['r2_u']):.2f} | {statistics.fmean(r['r2_v_task_mean']):.2f} |"
                     f" {changing} | {share} | {r['fit_s']:.0f} |")
    return "\n".join(lines)


def main() -> None:
    ap = OneLineParser(prog="tde_ablations.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--hidden", action="append", metavar="NAME=LOW:HIGH")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), metavar="NAME")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="applied to every variant")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="fit seeds, one (default) fit each")
    ap.add_argument("--probe-seeds", type=int, nargs="+", default=[2, 7])
    ap.add_argument("--probe-tasks", type=int, default=200)
    ap.add_argument("--probe-transitions", type=int, default=100)
    ap.add_argument("--changing-steps", type=int, default=0,
                    help="also score v along this many steps of the moving process (r2_v_changing)")
    ap.add_argument("--dynamics", default=None, help="the moving process's dynamics (with --changing-steps)")
    ap.add_argument("--uncertainty", default=None, help="its uncertainty (with --changing-steps)")
    ap.add_argument("--save-models", type=Path, metavar="DIR", help="keep every fitted model here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, appended; done variants skipped")
    args = ap.parse_args()
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant {unknown[0]!r}; choose from {', '.join(VARIANTS)}")
    if any(x < 0 for x in [*args.seeds, *args.probe_seeds]) or args.threads < 1:
        ap.error("--seeds and --probe-seeds must be >= 0, --threads >= 1")
    try:
        config_from_dict(key_values(args.set, "--set"))
        make_env(args.env, hidden=args.hidden or None).close()
    except UsageError as e:
        ap.error(str(e))
    torch.set_num_threads(args.threads)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if args.out.is_file():
        lines = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
        done = {(r["variant"], r["fit_seed"]): r for r in lines}
    rows = []
    for name in args.variants:
        for seed in args.seeds:
            if (name, seed) not in done:
                row = run_variant(name, seed, args)
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")
                done[name, seed] = row
                print(f"{name}, fit seed {seed}: r2_v {row['r2_v']} ({row['fit_s']:.0f} s)", flush=True)
            rows.append(done[name, seed])
    print(table(rows))


if __name__ == "__main__":
    run_script("tde_ablations.py", main)
