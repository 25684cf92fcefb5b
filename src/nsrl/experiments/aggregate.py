"""``nsrl aggregate DIR [DIR ...]``: scores of many runs per group, with interval estimates.

A group is the runs whose configs agree on everything but the seed: the config keys that differ
between the runs found under the folders (``train.seed`` aside) name the groups, as a sweep's grid
would. Each run's score is its mean train-episode return over the last third of its steps (or over
``window``), its eval return beside it (a run that has not reached its step target is counted in
``runs`` but not scored). Per group: the number of seeds scored, the mean, the interquartile
mean (IQM: the mean of the middle 50% of the seeds' scores) and 95% bootstrap intervals of both
over the seeds (:mod:`nsrl.experiments.stats`: rliable's method; with one task per group its
stratified bootstrap is the plain percentile bootstrap over runs). ``paired=(A, B)`` (or a list of
pairs): per-seed differences of agent B over agent A in every group of the other keys, mean ±
standard error, the percentage gain of the means, a bootstrap interval of the mean difference,
and the probability of improvement of B over A. A pair ``(KEY, A, B)`` compares the runs whose
``KEY`` is ``A`` with those whose ``KEY`` is ``B`` in the same way (say ``("tde.paper", "false",
"true")``: the paper's TDE against nsrl's, agent by agent); values are written as in a config file
(``false``, ``0.5``, ``high``). ``seeds``: only the runs of those seeds (say the seeds held out
while a study was built). :func:`format_paired_tables` prints the pairs as markdown tables, one
row per cell, with a verdict from the paired interval.
"""

from __future__ import annotations

import csv
import math
import os
import tomllib
from collections.abc import Collection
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


def window_returns(rows: list[dict[str, str]], steps: int, window: tuple[int, int] | None = None,
                   phase: str = "train") -> list[float]:
    """The returns of ``phase`` episodes over steps in ``(lo, hi]``, by default the last third."""
    if window is None:
        span = [r for r in rows if int(r["step"]) >= steps * 2 / 3]
    else:
        span = [r for r in rows if window[0] < int(r["step"]) <= window[1]]
    return [float(r["return"]) for r in span if r.get("phase", "train") == phase]


def run_score(rows: list[dict[str, str]], steps: int, window: tuple[int, int] | None) -> tuple[float, float]:
    """Mean train and eval return over steps in ``(lo, hi]``, by default the last third."""
    train, evals = window_returns(rows, steps, window), window_returns(rows, steps, window, "eval")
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


Pair = tuple[str, str] | tuple[str, str, str]  # (A, B): agents; (KEY, A, B): values of KEY


def aggregate(root: Path | list[Path], window: tuple[int, int] | None = None,
              paired: Pair | list[Pair] | None = None, seeds: Collection[int] | None = None
              ) -> dict[str, Any]:
    """The summary of every run under ``root`` (a folder or several; see the module docstring), as
    a JSON-able dict. ``paired``: one pair or a list of them; ``"paired"`` then holds every pair's
    entries. ``seeds``: only the runs of these seeds."""
    roots = [root] if isinstance(root, Path) else list(root)
    runs, seen = [], set()
    for r in (run for folder in roots for run in find_runs(folder)):
        if os.path.realpath(r) not in seen:  # a run under two of the folders counts once
            seen.add(os.path.realpath(r))
            runs.append(r)
    configs = {r: agent_config(tomllib.loads((r / "config.toml").read_text())) for r in runs}
    if seeds is not None:
        chosen = {r: c for r, c in configs.items() if c.get("train.seed", 0) in set(seeds)}
        if not chosen:
            here = sorted({int(c.get("train.seed", 0)) for c in configs.values()})
            raise UsageError(f"no runs of seeds {sorted(seeds)} under {', '.join(map(str, roots))};"
                             f" the seeds here: {', '.join(map(str, here))}")
        runs, configs = [r for r in runs if r in chosen], chosen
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
        group = groups.setdefault(tuple(repr(item["values"][k]) for k in keys), [])
        twin = next((i for i in group if i["seed"] == item["seed"]), None)
        if twin is not None:  # a copied run folder, or runs that differ only in bookkeeping
            raise UsageError(f"{twin['run']} and {item['run']} are runs of the same settings and seed"
                             f" {item['seed']}; aggregate folders that hold one of them")
        group.append(item)
    out_groups = []
    for items in groups.values():
        values = {k: _jsonable(v) for k, v in items[0]["values"].items()}
        scored = [i for i in items if not math.isnan(i["train"])]  # a run not yet in its window has none
        out_groups.append({
            **values, "n": len(scored), "runs": len(items), "seeds": [i["seed"] for i in scored],
            "scores": [i["train"] for i in scored],  # per seed, in the order of "seeds"
            "run_dirs": [i["run"] for i in scored],  # the runs of those scores
            **summary([i["train"] for i in items]),
            "eval": summary([i["eval"] for i in items]),
        })
    result: dict[str, Any] = {"root": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
                              "keys": keys, "window": list(window) if window else None,
                              "groups": out_groups}
    if paired is not None:
        pairs = [paired] if isinstance(paired, tuple) else paired
        pairs = [p if len(p) == 3 else ("agent", *p) for p in pairs]
        result["paired"] = [entry for pair in pairs for entry in paired_differences(per_run, keys, pair)]
    result["_runs"] = per_run  # for the tidy CSV; not printed
    return result


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def parse_pair(text: str) -> tuple[str, str, str]:
    """``A:B`` (two agents) as ``("agent", A, B)``, ``KEY=A:B`` as ``(KEY, A, B)``."""
    key, _, pair = text.partition("=") if "=" in text.partition(":")[0] else ("agent", "", text)
    left, sep, right = pair.rpartition(":")  # a value may hold ':' (m=0.5:2.0); the last one splits
    if not sep or not left or not right or not key:
        raise UsageError(f"bad --paired {text!r}: --paired takes A:B, two agent names, or KEY=A:B, two"
                         " values of a config key")
    return key, left, right


def pair_names(row: dict[str, Any]) -> tuple[str, str]:
    """A pair's two sides as its table names them: ``(B, A)``, or ``(KEY=B, KEY=A)``."""
    return ((row["b"], row["a"]) if "key" not in row
            else (f"{row['key']}={row['b']}", f"{row['key']}={row['a']}"))


PAIR_FIELDS = ("a", "b", "n", "seeds", "runs", "key", "train", "eval")
"""A pair's row's own fields; its other keys are the settings the row holds fixed."""


def pair_cell(row: dict[str, Any]) -> str:
    """The settings a pair's row holds fixed, as ``key=value, ...``."""
    return ", ".join(f"{k}={v}" for k, v in row.items() if k not in PAIR_FIELDS)


def shown(v: Any) -> str:
    """A config value as a config file writes it (``false``, ``0.5``, ``high``): how pairs name them."""
    import json

    return v if isinstance(v, str) else json.dumps(_jsonable(v))


def paired_differences(per_run: list[dict[str, Any]], keys: list[str], pair: tuple[str, str, str]
                       ) -> list[dict]:
    """``pair = (KEY, A, B)``: per seed, the run whose ``KEY`` is ``B`` minus the one whose ``KEY``
    is ``A``, in every cell of the other keys both sides have."""
    key, a_name, b_name = pair
    if key not in keys:
        if key == "agent":
            raise UsageError("--paired A:B compares agents, and all runs here have the same agent")
        raise UsageError(f"--paired {key}=A:B: {key} does not take two values in these runs; those that"
                         f" do: {', '.join(keys) or 'none'}")
    values = {shown(i["values"][key]) for i in per_run if i["values"][key] is not None}
    for name in (a_name, b_name):
        if name not in values:
            label = f"agent {name!r}" if key == "agent" else f"{key} = {name}"
            raise UsageError(f"--paired: no runs of {label} here; {'agents' if key == 'agent' else key}:"
                             f" {', '.join(sorted(values))}")
    side = {i["run"]: shown(i["values"][key]) for i in per_run if i["values"][key] is not None}
    sides = [i for i in per_run if side.get(i["run"]) in (a_name, b_name)]

    # Keys of one side's own sections (missing in the other's runs) do not separate the pairs.
    def has(name: str, k: str) -> bool:
        return all(i["values"][k] is not None for i in sides if side[i["run"]] == name)

    others = [k for k in keys if k != key and has(a_name, k) and has(b_name, k)]
    # Within a cell, a side's own keys (say tde-ogd's tde.paper against sac) split it further: each
    # of its groups is paired with each of the other side's.
    cells: dict[tuple, dict[tuple, dict[Any, dict[str, Any]]]] = {}
    for i in sides:
        cell = cells.setdefault(tuple(repr(i["values"][k]) for k in others), {})
        own = tuple((k, repr(i["values"][k])) for k in keys
                    if k != key and k not in others and i["values"][k] is not None)
        cell.setdefault((side[i["run"]], own), {})[i["seed"]] = i
    out = []
    for cell in cells.values():
        for (name_a, own_a), a in cell.items():
            for (name_b, own_b), b in cell.items():
                # Two groups pair where they agree on the own keys both have (tde.paper, say, when
                # pairing by env.uncertainty); the others are shown per side.
                da, db = dict(own_a), dict(own_b)
                agree = all(da[k] == db[k] for k in da.keys() & db.keys())
                if (name_a, name_b) == (a_name, b_name) and agree:
                    out += _paired_row(a, b, others, (own_a, own_b), pair)
    if not out:
        both = "agents" if key == "agent" else "sides"
        named = f"{a_name}:{b_name}" if key == "agent" else f"{key}={a_name}:{b_name}"
        raise UsageError(f"--paired {named}: no seed has a finished run of both {both}"
                         + _what_splits(sides, others, side, a_name, b_name))
    return out


def _paired_row(a: dict[Any, dict[str, Any]], b: dict[Any, dict[str, Any]], others: list[str],
                own: tuple[tuple, tuple], pair: tuple[str, str, str]) -> list[dict[str, Any]]:
    """The per-seed differences of ``b``'s runs over ``a``'s (each ``{seed: run}``) as one row
    (none without a seed where both have finished). ``own``: each side's own keys, shown in it
    (a key both sides have once; one only a side has as ``KEY (A)`` or ``KEY (B)``)."""
    key, a_name, b_name = pair
    seeds = sorted(s for s in set(a) & set(b) if not (math.isnan(a[s]["train"]) or math.isnan(b[s]["train"])))
    if not seeds:
        return []
    va, vb = a[seeds[0]]["values"], b[seeds[0]]["values"]
    own_a, own_b = dict(own[0]), dict(own[1])
    row: dict[str, Any] = {k: _jsonable(va[k]) for k in others}
    for k in sorted(own_a.keys() & own_b.keys()):
        row[k] = _jsonable(va[k])
    row.update({f"{k} ({a_name})": _jsonable(va[k]) for k in sorted(own_a.keys() - own_b.keys())})
    row.update({f"{k} ({b_name})": _jsonable(vb[k]) for k in sorted(own_b.keys() - own_a.keys())})
    row.update(a=a_name, b=b_name, n=len(seeds), seeds=seeds,
               runs={"a": [a[s]["run"] for s in seeds], "b": [b[s]["run"] for s in seeds]})
    if key != "agent":
        row["key"] = key
    for metric in ("train", "eval"):
        d = np.array([b[s][metric] - a[s][metric] for s in seeds])
        base = float(np.mean([a[s][metric] for s in seeds]))
        se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.nan
        base_ci = stats.interval(np.array([a[s][metric] for s in seeds]), "mean")
        row[metric] = {"diff_mean": float(d.mean()), "diff_se": se, "ci95": stats.interval(d, "mean"),
                       "gain_pct": float(100 * d.mean() / abs(base)) if base else math.nan,
                       "base_mean": base, "base_ci95": base_ci,
                       "prob_improvement": stats.probability_of_improvement(
                           [b[s][metric] for s in seeds], [a[s][metric] for s in seeds]),
                       "diffs": d.tolist()}  # per seed, in the order of "seeds"
    return [row]


def _what_splits(per_run: list[dict[str, Any]], keys: list[str], side: dict[str, str], a_name: str,
                 b_name: str) -> str:
    """The settings on which every run of side A differs from every run of side B, said."""
    def values(name: str, k: str) -> set[str]:
        return {repr(_jsonable(i["values"][k])) for i in per_run if side[i["run"]] == name}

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
        where, named = pair_cell(row), pair_names(row)
        lines.append(f"{named[0]} - {named[1]} ({where or 'all runs'}; seeds {row['seeds']}):")
        for m in ("train", "eval"):
            r = row[m]
            if math.isnan(r["diff_mean"]):
                lines.append(f"  {m}: no {m} episodes in the window")
                continue
            lo, hi = r["base_ci95"]
            # A percentage of a base whose interval holds 0 (or that is 0) measures nothing.
            pct = (f"{r['gain_pct']:+.1f}%" if r["base_mean"] and not lo <= 0 <= hi
                   else f"no percentage ({named[1]}'s interval holds 0)")
            ahead = sum(x > 0 for x in r["diffs"])
            lines.append(f"  {m}: {r['diff_mean']:+.2f} ± {r['diff_se']:.2f}, 95% CI {ci(r['ci95'])}, {pct};"
                         f" {named[0]} ahead on {ahead} of {len(r['diffs'])} seeds,"
                         f" P(improvement) {r['prob_improvement']:.2f}")
    return "\n".join(lines)


FIRST_LOOK = 5
"""Below this many paired seeds a verdict is marked a first look: a bootstrap over 2-4 seeds has
few distinct resamples, and its interval is little more than the range of the differences."""


def verdict(row: dict[str, Any], metric: str = "train") -> str:
    """What the paired 95% interval of a pair's row says: which side is ahead, or neither (marked
    a first look below :data:`FIRST_LOOK` seeds)."""
    lo, hi = row[metric]["ci95"]
    if math.isnan(lo) or math.isnan(hi):
        return "too few seeds"
    b, a = pair_names(row)
    if lo > 0:
        said = f"{b} ahead (interval above 0)"
    elif hi < 0:
        said = f"{a} ahead (interval below 0)"
    else:
        said = "not told apart (interval holds 0)"
    return said if row["n"] >= FIRST_LOOK else f"{said}; a first look at {row['n']} seeds"


def format_paired_tables(result: dict[str, Any]) -> str:
    """Each pair of ``result["paired"]`` as a markdown table: one row per cell, B - A in train and
    eval score with its paired 95% interval, the seeds where B is ahead, rliable's P(improvement)
    (train) and the verdict (:func:`verdict`, train score)."""

    def diff(r: dict[str, Any]) -> str:
        lo, hi = r["ci95"]
        ci = "" if math.isnan(lo) else f" [{lo:+.2f}, {hi:+.2f}]"
        return "-" if math.isnan(r["diff_mean"]) else f"{r['diff_mean']:+.2f}{ci}"

    tables: dict[tuple, list[dict[str, Any]]] = {}
    for row in result.get("paired", []):
        tables.setdefault((row.get("key", "agent"), row["a"], row["b"]), []).append(row)
    out = []
    for rows in tables.values():
        b, a = pair_names(rows[0])
        # every row's settings, in the order they first appear (a side's own keys, say tde.paper
        # (B), are in some rows only; a row without one shows "-")
        cells = list(dict.fromkeys(k for row in rows for k in row if k not in PAIR_FIELDS))
        head = [*cells, "seeds", f"{b} - {a} (train) [paired 95% CI]", f"seeds with {b} ahead",
                "P(improvement)", "eval [paired 95% CI]", "verdict"]
        lines = [f"{b} - {a}, paired by seed:", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in rows:
            t = row["train"]
            ahead = sum(x > 0 for x in t["diffs"])
            seeds = row["seeds"]
            span = (f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1))
                    else ",".join(map(str, seeds)))
            vals = [str(row[k]) if k in row else "-" for k in cells]
            vals += [f"{span} ({row['n']})", diff(t), f"{ahead} of {len(t['diffs'])}",
                     f"{t['prob_improvement']:.2f}", diff(row["eval"]), verdict(row)]
            lines.append("| " + " | ".join(vals) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out)
