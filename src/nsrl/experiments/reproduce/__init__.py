"""``nsrl reproduce fig3|fig4|fig5|fig7|fig8|all --budget smoke|small|full --out DIR``.

Each figure of the paper is one or more panels; each panel is a sweep file,
``configs/paper/<budget>/<figure>_<panel>.toml`` (``nsrl sweep`` runs any of them alone). The runs
of a panel live in ``DIR/runs/<panel>/``, shared between figures: Fig. 4's Nav2D cell at high
dynamics and high uncertainty holds the same runs as Fig. 3's Nav2D panel, and Fig. 5's
``tde-ogd`` runs are Fig. 4's, so ``all`` trains each run once. Every run of every requested figure
goes into one pool (local processes or Ray tasks, as in ``nsrl sweep``); a rerun goes on where it
stopped. Then each figure is written from its finished runs:

- ``DIR/figN.png``: learning curves (mean over seeds, 95% bootstrap band) or final-performance
  bars (mean, 95% bootstrap interval), in the paper's layout;
- ``DIR/figN.csv``: the numbers behind the picture;
- ``DIR/figN.md``: the paper's claims beside ours with 95% stratified-bootstrap intervals over
  seeds, the scores of every group, the check that the ``oracle`` beats ``sac`` (that the hidden
  parameter matters at this budget), and how the numbers were made;
- ``DIR/claims.md`` and ``DIR/claims.csv``: the lead table, every claim of every figure whose runs
  have all ended (paper, ours with its paired interval, P(improvement), verdict), rewritten at the
  start and whenever a run ends; the figures still waiting are listed with how many runs ended.

A run's score is ``nsrl aggregate``'s: its mean train-episode return over the last third of its
steps (its eval return beside it). The paper states its claims as percentages: a gain of B over A
is ``100 (mean_B - mean_A) / |mean_A|``, a drop from A to B is ``100 (mean_A - mean_B) / |mean_A|``,
averaged over the cells the paper averages over; the interval resamples the seeds of every group
independently (rliable's stratified bootstrap), and the absolute difference is given beside it,
since a percentage of a mean near zero says little.
"""

from __future__ import annotations

import shlex
import time
from pathlib import Path
from typing import Any

import tomli_w

from nsrl.experiments.reproduce.claims import FIGURES, Claim, Contrast, Figure, drop, gain, sel
from nsrl.experiments.reproduce.plan import (
    BUDGETS,
    CONFIG_DIR,
    MARKER,
    check_budget,
    configs_id,
    describe,
    only_agents,
    parse_figures,
    plan,
    sweep_file,
)
from nsrl.experiments.reproduce.report import RunScore, claim_value, pick, verdict, write_claims, write_figure
from nsrl.experiments.sweep import SweepRun, check_backend, check_unchanged, execute, record, status

__all__ = ["BUDGETS", "CONFIG_DIR", "FIGURES", "Claim", "Contrast", "Figure", "RunScore", "claim_value",
           "describe", "drop", "gain", "pick", "plan", "reproduce", "sel", "verdict"]


def reproduce(names: list[str], budget: str, out: Path, backend: str = "local", workers: int | None = None,
              address: str | None = None, config_dir: Path = CONFIG_DIR, echo: Any = print,
              live: bool = False, command: str | None = None, pack: int = 1,
              agents: list[str] | None = None) -> dict[str, Any]:
    """Train (or go on with) every run the figures need, then write each figure's PNG, CSV and MD
    (each as soon as all its runs have ended). ``command``: how it was called, for the pages;
    ``pack``: seeds of a run trained up to that many to a process (``nsrl sweep --pack``);
    ``agents``: train only these agents' runs now (the bounds first, say), the rest later."""
    figs = parse_figures(names)
    check_backend(backend, workers, address, pack)
    layout = plan(figs, budget, out, config_dir)
    # The lead table lists every figure whose sweep files are there (a --configs folder may hold
    # only some), checked before anything is written.
    every_figure = plan([f for f in FIGURES if all(sweep_file(config_dir, budget, f, p).is_file()
                                                   for p in FIGURES[f].panels)], budget, out, config_dir)
    check_budget(out, budget, config_dir)
    unique: dict[Path, SweepRun] = {}
    for panels in layout.values():
        for runs in panels.values():
            for r in runs:
                check_unchanged(r)
                unique.setdefault(r.out, r)
    # Figure by figure (each is written as soon as its runs end), and within one seed by seed (the
    # sort is stable: grid order within a seed): a campaign stopped anywhere holds whole seeds of a
    # figure's groups, so its contrasts can be paired by seed.
    figure_of = {}
    for k, panels in enumerate(layout.values()):
        for runs in panels.values():
            for r in runs:
                figure_of.setdefault(r.out, k)
    unique = dict(sorted(only_agents(unique, agents).items(),
                         key=lambda kv: (figure_of[kv[0]], kv[1].config.train.seed)))
    for fig, panels in layout.items():
        for panel, runs in panels.items():
            path = sweep_file(config_dir, budget, fig, panel)
            record(path, out / "runs" / panel, runs, f"{fig}.sweep.toml")
    (out / MARKER).write_text(tomli_w.dumps({"budget": budget, "configs": configs_id(config_dir)}))
    t0 = time.time()
    command = command or shlex.join(["nsrl", "reproduce", *names, "--budget", budget, "--out", str(out)])
    written: dict[str, dict[str, str]] = {}
    ended: set[Path] = {r.out for r in unique.values() if status(r) == "done"}

    lead: dict[str, str] = {}

    def write_lead() -> None:
        try:
            lead.update(write_claims(out, budget, every_figure))
        except Exception as e:  # a damaged run file: said, and the runs go on
            echo(f"reproduce: could not write claims.md: {type(e).__name__}: {e}")

    def write_ready(run: SweepRun | None = None) -> None:
        """Each figure as soon as all its runs have ended (a long ``all`` shows figures early), then
        the lead table of the claims (its waiting figures' counts change with every run)."""
        if run is not None:
            ended.add(run.out)
        for fig, panels in layout.items():
            if fig not in written and all(r.out in ended for rs in panels.values() for r in rs):
                try:
                    written[fig] = write_figure(FIGURES[fig], budget, panels, out, command,
                                                time.time() - t0, config_dir)
                except Exception as e:  # a damaged run file: the other runs and figures go on
                    written[fig] = {"error": f"{type(e).__name__}: {e}"}
                    echo(f"reproduce: could not write {fig}: {written[fig]['error']}")
                    continue
                echo(f"reproduce: wrote {written[fig]['md']}")
        write_lead()

    write_ready()
    ran = execute(list(unique.values()), backend, workers, address, echo, live, after=write_ready, pack=pack)
    broken = sum("error" in w for w in written.values())
    return {"figures": written, "claims": lead, "failed": ran["failed"] + broken, "runs": ran["runs"]}
