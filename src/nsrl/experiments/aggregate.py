"""``nsrl aggregate DIR``: scores of many runs per group, with interval estimates.

A group is the runs whose configs agree on everything but the seed: the config keys that differ
between the runs found under ``DIR`` (``train.seed`` aside) name the groups, as a sweep's grid
would. Each run's score is its mean train-episode return over the last third of its steps (or over
``window``), its eval return beside it (a run that has not reached its step target is counted in
``runs`` but not scored). Per group: the number of seeds scored, the mean, the interquartile
mean (IQM: the mean of the middle 50% of the seeds' scores) and 95% bootstrap intervals of both
over the seeds (:mod:`nsrl.experiments.stats`: rliable's method; with one task per group its
stratified bootstrap is the plain percentile bootstrap over runs). ``paired=(A, B)`` (or a list of
pairs): per-seed differences of agent B over agent A in every group of the other keys, mean ±
standard error, the percentage gain of the means, a bootstrap interval of the mean difference,
and the probability of improvement of B over A.
"""

from __future__ import annotations

import csv
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.errors import UsageError
from nsrl.experiments import stats
from nsrl.experiments.run_folder import RunFolder


def find_runs(root: Path) -> list[Path]:
    """Run folders under ``root`` (``root`` itself included): a ``config.toml`` and a ``metrics.csv``.

    Symbolic links to folders are followed, so a folder of links to chosen runs aggregates just
    those; a folder reached twice (a link to a run beside the run, a link cycle) counts once.
    """
    if not root.is_dir():
        raise UsageError(f"folder {str(root)!r} not found")
    runs, seen = [], set()
    for here, subdirs, files in os.walk(root, followlinks=True):
        real = os.path.realpath(here)
        if real in seen:
            subdirs[:] = []
            continue
        seen.add(real)
        subdirs.sort()  # of two names for one folder, the one walked first counts
        if "config.toml" in files and "metrics.csv" in files:
            runs.append(Path(here))
    runs.sort(key=lambda run: run / "config.toml")
    if not runs:
        raise UsageError(f"{root} holds no runs (folders with config.toml and metrics.csv)")
    return runs


#: Settings that change how a run is kept, not what it learns: they never split groups.
BOOKKEEPING = frozenset({"train.checkpoint_every", "train.log_every"})


def flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a nested config; lists become tuples so they can be compared and grouped."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flat(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def agent_config(data: dict[str, Any]) -> dict[str, Any]:
    """The flat config of the settings the run's agent reads: agent, env, train and its own sections
    (a config written before runs kept only those holds every agent's defaults)."""
    from nsrl.agents import AGENT_SECTIONS

    keep = {"agent", "env", "train", *AGENT_SECTIONS.get(str(data.get("agent")), tuple(data))}
    return flat({k: v for k, v in data.items() if k in keep})


def finished(run: Path, steps: int) -> bool:
    """Whether the run reached its step target (:meth:`RunFolder.status`)."""
    return RunFolder(run).status(steps) == "done"


def read_rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def run_score(rows: list[dict[str, str]], steps: int, window: tuple[int, int] | None) -> tuple[float, float]:
    """Mean train and eval return over steps in ``(lo, hi]``, by default the last third."""
    if window is None:
        span = [r for r in rows if int(r["step"]) >= steps * 2 / 3]
    else:
        span = [r for r in rows if window[0] < int(r["step"]) <= window[1]]
    train = [float(r["return"]) for r in span if r.get("phase", "train") == "train"]
    evals = [float(r["return"]) for r in span if r.get("phase") == "eval"]
    return (float(np.mean(train)) if train else math.nan, float(np.mean(evals)) if evals else math.nan)


def summary(x: list[float]) -> dict[str, Any]:
    a = np.asarray([v for v in x if not math.isnan(v)], dtype=np.float64)
    if len(a) == 0:
        nan2 = [math.nan, math.nan]
        return {"mean": math.nan, "iqm": math.nan, "ci95": nan2, "iqm_ci95": nan2}
    return {"mean": float(a.mean()), "iqm": float(stats.iqm(a)), "ci95": stats.interval(a, "mean"),
            "iqm_ci95": stats.interval(a, "iqm")}


def parse_window(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    try:
        window = (int(lo), int(hi))
    except ValueError:
        window = None
    if not sep or window is None or window[0] >= window[1]:
        raise UsageError(f"bad --window {text!r}: expected LO:HI, two step counts with LO < HI")
    return window


def aggregate(root: Path, window: tuple[int, int] | None = None,
              paired: tuple[str, str] | list[tuple[str, str]] | None = None) -> dict[str, Any]:
    """The summary of every run under ``root`` (see the module docstring), as a JSON-able dict.
    ``paired``: one ``(A, B)`` or a list of them; ``"paired"`` then holds every pair's entries."""
    runs = find_runs(root)
    configs = {r: agent_config(tomllib.loads((r / "config.toml").read_text())) for r in runs}
    every_key = sorted({k for c in configs.values() for k in c})
    # A key names groups where runs that have it disagree on it (a key only some runs have, e.g.
    # another agent's section, does not split runs that agree on it).
    keys = [k for k in every_key if k != "train.seed" and k not in BOOKKEEPING
            and len({repr(c[k]) for c in configs.values() if k in c}) > 1]
    per_run = []
    for r in runs:
        c = configs[r]
        rows = read_rows(r)
        train, ev = run_score(rows, int(c.get("train.steps", 0)), window)
        if not finished(r, int(c.get("train.steps", 0))):
            train = ev = math.nan  # a run still going is not scored (its window is not complete)
        per_run.append({"run": str(r), "seed": c.get("train.seed"), "values": {k: c.get(k) for k in keys},
                        "train": train, "eval": ev, "rows": rows})
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for item in per_run:
        groups.setdefault(tuple(repr(item["values"][k]) for k in keys), []).append(item)
    out_groups = []
    for items in groups.values():
        values = {k: _jsonable(v) for k, v in items[0]["values"].items()}
        scored = [i for i in items if not math.isnan(i["train"])]  # a run not yet in its window has none
        out_groups.append({
            **values, "n": len(scored), "runs": len(items), "seeds": [i["seed"] for i in scored],
            "scores": [i["train"] for i in scored],  # per seed, in the order of "seeds"
            **summary([i["train"] for i in items]),
            "eval": summary([i["eval"] for i in items]),
        })
    result: dict[str, Any] = {"root": str(root), "keys": keys, "window": list(window) if window else None,
                              "groups": out_groups}
    if paired is not None:
        pairs = [paired] if isinstance(paired, tuple) else paired
        result["paired"] = [entry for pair in pairs for entry in paired_differences(per_run, keys, pair)]
    result["_runs"] = per_run  # for the tidy CSV; not printed
    return result


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def paired_differences(per_run: list[dict[str, Any]], keys: list[str], pair: tuple[str, str]) -> list[dict]:
    a_name, b_name = pair
    if "agent" not in keys:
        raise UsageError("--paired A:B compares agents, and all runs here have the same agent")
    agents = {i["values"]["agent"] for i in per_run}
    for name in pair:
        if name not in agents:
            raise UsageError(f"--paired: no runs of agent {name!r} here; agents: {', '.join(sorted(agents))}")
    # Keys of one agent's own sections (missing in the other's runs) do not separate the pairs.
    def has(agent: str, k: str) -> bool:
        return all(i["values"][k] is not None for i in per_run if i["values"]["agent"] == agent)

    others = [k for k in keys if k != "agent" and has(a_name, k) and has(b_name, k)]
    cells: dict[tuple, dict[str, dict[Any, dict[str, Any]]]] = {}
    for i in per_run:
        cell = cells.setdefault(tuple(repr(i["values"][k]) for k in others), {})
        cell.setdefault(i["values"]["agent"], {})[i["seed"]] = i
    out = []
    for cell in cells.values():
        a, b = cell.get(a_name, {}), cell.get(b_name, {})
        seeds = sorted(s for s in set(a) & set(b)
                       if not (math.isnan(a[s]["train"]) or math.isnan(b[s]["train"])))
        if not seeds:
            continue
        row: dict[str, Any] = {k: _jsonable(a[seeds[0]]["values"][k]) for k in others}
        row.update(a=a_name, b=b_name, n=len(seeds), seeds=seeds)
        for metric in ("train", "eval"):
            d = np.array([b[s][metric] - a[s][metric] for s in seeds])
            base = float(np.mean([a[s][metric] for s in seeds]))
            se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.nan
            row[metric] = {"diff_mean": float(d.mean()), "diff_se": se, "ci95": stats.interval(d, "mean"),
                           "gain_pct": float(100 * d.mean() / abs(base)) if base else math.nan,
                           "prob_improvement": stats.probability_of_improvement(
                               [b[s][metric] for s in seeds], [a[s][metric] for s in seeds]),
                           "diffs": d.tolist()}  # per seed, in the order of "seeds"
        out.append(row)
    if not out:
        raise UsageError(f"--paired {a_name}:{b_name}: no seed has a finished run of both agents"
                         + _what_splits(per_run, others, a_name, b_name))
    return out


def _what_splits(per_run: list[dict[str, Any]], keys: list[str], a_name: str, b_name: str) -> str:
    """The settings on which every run of agent A differs from every run of agent B, said."""
    def values(agent: str, k: str) -> set[str]:
        return {repr(_jsonable(i["values"][k])) for i in per_run if i["values"]["agent"] == agent}

    split = [k for k in keys if not values(a_name, k) & values(b_name, k)]
    if not split:
        return " (their runs share settings but no finished seed)"
    said = "; ".join(f"{k}: {', '.join(sorted(values(a_name, k)))} against "
                     f"{', '.join(sorted(values(b_name, k)))}" for k in split[:3])
    return f"; their runs differ in {said}"


def write_tidy_csv(result: dict[str, Any], path: Path) -> Path:
    """One row per run and metrics row: the group's values, the seed, the run folder, the metrics."""
    keys = result["keys"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*keys, "seed", "run", "step", "episode", "return", "length", "phase"])
        for item in result["_runs"]:
            values = [_jsonable(item["values"][k]) for k in keys]
            for r in item["rows"]:
                w.writerow([*values, item["seed"], item["run"], r["step"], r["episode"], r["return"],
                            r["length"], r.get("phase", "train")])
    return path


def format_table(result: dict[str, Any]) -> str:
    """The groups as a markdown table (and the paired differences, if asked for)."""
    keys = result["keys"]

    def ci(c: list[float]) -> str:
        return "-" if any(math.isnan(v) for v in c) else f"[{c[0]:.2f}, {c[1]:.2f}]"

    head = [*keys, "n", "mean", "IQM", "95% CI (mean)", "eval mean", "eval 95% CI"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in result["groups"]:
        cells = [str(g[k]) for k in keys]
        cells += [str(g["n"]), f"{g['mean']:.2f}", f"{g['iqm']:.2f}", ci(g["ci95"]),
                  f"{g['eval']['mean']:.2f}", ci(g["eval"]["ci95"])]
        lines.append("| " + " | ".join(cells) + " |")
    for row in result.get("paired", []):
        lines.append("")
        where = ", ".join(f"{k}={row[k]}" for k in keys if k in row)
        lines.append(f"{row['b']} - {row['a']} ({where or 'all runs'}; seeds {row['seeds']}):")
        for m in ("train", "eval"):
            r = row[m]
            lines.append(f"  {m}: {r['diff_mean']:+.2f} ± {r['diff_se']:.2f}, 95% CI {ci(r['ci95'])},"
                         f" {r['gain_pct']:+.1f}%")
    return "\n".join(lines)
