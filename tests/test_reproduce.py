"""``nsrl reproduce``: the paper's sweep files agree, claims are computed right, figures are written
from finished runs, and bad input is one line and exit 2. No training here (the CI smoke run of a
figure is in ``.ci/run``); runs are written as a finished run leaves them."""

import csv
import io
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from nsrl.cli import main
from nsrl.errors import UsageError
from nsrl.experiments.config import dump_config
from nsrl.experiments.reproduce import (
    BUDGETS,
    CONFIG_DIR,
    FIGURES,
    Claim,
    RunScore,
    claim_value,
    drop,
    gain,
    pick,
    plan,
    reproduce,
    verdict,
)
from nsrl.experiments.sweep import Progress


@pytest.mark.parametrize("budget", BUDGETS)
def test_the_paper_sweep_files_expand_agree_where_shared_and_run_every_claimed_group(budget, tmp_path):
    layout = plan(list(FIGURES), budget, tmp_path)  # raises if two figures give a shared run other settings
    for fig, panels in layout.items():
        runs = [r for rs in panels.values() for r in rs]
        keys = [{"panel": p, "agent": r.config.agent, "dynamics": str(r.config.env.dynamics),
                 "uncertainty": str(r.config.env.uncertainty)} for p, rs in panels.items() for r in rs]
        for claim in FIGURES[fig].claims:
            for c in claim.contrasts:
                for selector in (c.ref, c.new):
                    assert any(all(k[a] == b for a, b in selector) for k in keys), (fig, budget, selector)
        assert len({r.config.train.seed for r in runs}) >= 2  # an interval needs two seeds
    def outs(fig, panel, agents=None):
        return {r.out for r in layout[fig][panel] if agents is None or r.config.agent in agents}

    # Shared runs: Fig. 5's tde-ogd are Fig. 4's; Fig. 3's and 7's agents that Fig. 4 and 8 also run.
    assert outs("fig5", "nav2d", {"tde-ogd"}) <= outs("fig4", "nav2d")
    for curves, bars, panel in (("fig3", "fig4", "nav2d"), ("fig7", "fig8", "drone")):
        both = {r.config.agent for r in layout[bars][panel]}
        assert outs(curves, panel, both) and outs(curves, panel, both) <= outs(bars, panel)


def score(agent, value, seed, **keys):
    return RunScore(run=None, keys={"panel": "p", "agent": agent, "dynamics": "high", "uncertainty": "high",
                                    **keys}, seed=seed, scored=True, train=value, eval=math.nan)


def test_gain_and_drop_are_the_papers_percentages_with_intervals_that_hold_the_point():
    scores = [score("b", v, s) for s, v in enumerate([2.0, 4.0, 3.0])]
    scores += [score("a", v, s) for s, v in enumerate([1.0, 1.5, 0.5])]
    v = claim_value(gain("b over a", 46.4, "b", "a", [{"panel": "p"}]), scores)
    assert v["pct"] == pytest.approx(200.0) and v["diff"] == pytest.approx(2.0)
    assert v["pct_ci"][0] <= 200.0 <= v["pct_ci"][1] and v["diff_ci"][0] > 0 and v["min_seeds"] == 3
    assert verdict(gain("b over a", 46.4, "b", "a", [{}]), v) == "larger than the paper's"
    # A drop from low to high uncertainty, averaged over two dynamics cells: (10% + 50%) / 2.
    grid = [score("x", 10.0, s, dynamics=d, uncertainty="low") for d in ("low", "high") for s in (0, 1)]
    grid += [score("x", h, s, dynamics=d, uncertainty="high")
             for d, h in (("low", 9.0), ("high", 5.0)) for s in (0, 1)]
    cells = [{"dynamics": "low"}, {"dynamics": "high"}]
    claim = drop("x drop", 17.3, "x", "uncertainty", "low", "high", cells)
    v = claim_value(claim, grid)
    assert v["pct"] == pytest.approx(30.0) and v["diff"] == pytest.approx(3.0)
    assert v["pct_ci"] == pytest.approx([30.0, 30.0])  # no spread over seeds, no width
    assert verdict(claim, v) == "larger than the paper's"
    missing = claim_value(gain("c over a", 1.0, "c", "a", [{}]), scores)
    assert "agent=c" in missing["missing"][0] and verdict(claim, missing).startswith("not measured")


def test_a_claim_is_paired_by_seed_and_its_verdict_uses_the_paired_interval():
    # b is a's seed plus 0.5, up to a small wobble: the seeds spread both groups widely.
    base = [0.0, 4.0, 1.0, 6.0, 2.0, 8.0, 3.0, 5.0]
    wobble = [0.1, -0.1, 0.05, -0.05, 0.1, 0.0, -0.1, 0.05]
    scores = [score("a", 10.0 + v, k) for k, v in enumerate(base)]
    scores += [score("b", 10.5 + v + w, k) for k, (v, w) in enumerate(zip(base, wobble, strict=True))]
    scores.append(score("b", 30.0, 99))  # a seed a did not run: left out of the pairs
    claim = gain("b over a", 46.4, "b", "a", [{}])
    v = claim_value(claim, scores)
    p = v["paired"]
    assert p["seeds"] == list(range(8)) and p["n"] == 8 and p["positive"] == 8
    assert p["diff"] == pytest.approx(0.5 + np.mean(wobble)) and 0.4 < p["diff_ci"][0] < p["diff_ci"][1] < 0.6
    assert v["diff_ci"][0] < 0 < v["diff_ci"][1]  # unpaired (with seed 99) the gain is lost in the spread
    assert 0 < p["pct_ci"][0] < p["pct_ci"][1] < 46.4
    assert verdict(claim, v) == "smaller than the paper's"
    assert 0.5 < v["poi"] < 0.8 and v["poi_ci"][0] < 0.5 < v["poi_ci"][1]
    # A drop's direction: the probability that the score drops, and the seeds whose score dropped.
    fall = drop("a falls", None, "a", "uncertainty", "low", "high", [{}])
    grid = [score("a", 5.0 - k, k, uncertainty="low") for k in range(4)]
    grid += [score("a", 4.0 - k + (0.5 if k == 3 else 0), k, uncertainty="high") for k in range(4)]
    d = claim_value(fall, grid)
    assert d["paired"]["positive"] == 4 and d["paired"]["per_seed"] == pytest.approx([1, 1, 1, 0.5])
    low, high = np.array([5.0, 4.0, 3.0, 2.0]), np.array([4.0, 3.0, 2.0, 1.5])
    ties = (low[:, None] == high[None, :]).mean()
    assert d["poi"] == pytest.approx((low[:, None] > high[None, :]).mean() + ties / 2) and ties > 0


def test_verdicts_say_inconclusive_where_the_interval_holds_0_and_the_paper():
    c = Claim("t", 10.0, "+10%", 1, ())
    assert verdict(c, {"pct_ci": [-50.0, 40.0]}).startswith("inconclusive")
    assert verdict(c, {"pct_ci": [5.0, 40.0]}).startswith("consistent")
    assert verdict(c, {"pct_ci": [-40.0, -20.0]}) == "smaller than the paper's, and of the opposite sign"
    none = Claim("t", 0.0, "no significant drop", -1, ())
    assert verdict(none, {"pct_ci": [5.0, 9.0]}).startswith("a significant drop")
    assert verdict(c, {"pct_ci": [math.nan, math.nan]}) == "one seed: no interval"


def fake_finished_runs(runs, value):
    """Each run folder as a finished run leaves it: config, metrics, final checkpoint."""
    for r in runs:
        r.out.mkdir(parents=True)
        (r.out / "config.toml").write_text(dump_config(r.config))
        steps = r.config.train.steps
        with open(r.out / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["step", "episode", "return", "length", "phase", "wall_time"])
            for k, step in enumerate(range(steps // 4, steps + 1, steps // 4)):
                w.writerow([step, k, value(r), steps // 4, "train", 1.0 * step])
        (r.out / "checkpoints").mkdir()
        (r.out / "checkpoints" / f"step_{steps:010d}.pt").write_bytes(b"")


def test_reproduce_writes_figures_from_finished_runs_without_training_them_again(tmp_path):
    out = tmp_path / "rep"
    layout = plan(["fig4", "fig7"], "smoke", out)
    every = {r.out: r for panels in layout.values() for rs in panels.values() for r in rs}
    level = {"tde-ogd": 3.0, "lilac": 2.0, "oracle": 4.0}
    fake_finished_runs(every.values(), lambda r: level.get(r.config.agent, 1.0) + 0.1 * r.config.train.seed)
    echoed = []
    result = reproduce(["fig4", "fig7"], "smoke", out, workers=1, echo=echoed.append)
    assert result["failed"] == 0 and set(result["runs"].values()) == {"done"}
    assert any("0 to run" in line for line in echoed)
    for fig in ("fig4", "fig7"):
        assert (out / f"{fig}.png").stat().st_size > 5000
        md = (out / f"{fig}.md").read_text()
        assert "| claim | paper | ours [paired 95% CI] |" in md
        assert "nsrl reproduce fig4 fig7 --budget smoke" in md
        assert (out / f"{fig}_profile.png").stat().st_size > 5000
        profile = list(csv.DictReader((out / f"{fig}_profile.csv").read_text().splitlines()))
        assert {r["agent"] for r in profile} >= {"tde-ogd", "sac", "oracle"}
    fig7 = (out / "fig7.md").read_text()
    # tde-ogd 3.05 vs lilac 2.05 (mean over seeds 0, 1): +48.8%, the paper's +67.4%. Paired by seed the
    # gain is +1.00 on both seeds, so its interval has no width; unpaired, the seeds' spread shows.
    assert ("| `tde-ogd` over `lilac` | +67.4% | +48.8% [+47.6%, +50.0%] | +1.00 [1.00, 1.00]"
            " | [+42.9%, +55.0%]; [0.90, 1.10] | 1.00 [1.00, 1.00] | 2 of 2 |") in fig7
    assert ("| drone | high | high | +3.00 [3.00, 3.00] | [2.90, 3.10] | 1.00 [1.00, 1.00] | 2 of 2 | +285.7%"
            " | yes |") in fig7
    # The lead table: every claim of the written figures, ours as on their pages; the others pending.
    lead = (out / "claims.md").read_text()
    assert ("| [fig7](fig7.md) | `tde-ogd` over `lilac` | +67.4% | +48.8% [+47.6%, +50.0%]"
            " | 1.00 [1.00, 1.00] | 2 of 2 |") in lead
    assert "- fig5: 6 of 18 runs finished" in lead and "- fig3:" in lead and "- fig8:" in lead
    claims = list(csv.DictReader((out / "claims.csv").read_text().splitlines()))
    assert [r["figure"] for r in claims] == ["fig4"] * len(FIGURES["fig4"].claims) + ["fig7"]
    assert float(claims[-1]["pct_lo"]) == pytest.approx(47.6, abs=0.05) and claims[-1]["n"] == "2"
    assert all(f"| [fig4](fig4.md) | {c.text} |" in lead for c in FIGURES["fig4"].claims)
    rows = list(csv.DictReader((out / "fig4.csv").read_text().splitlines()))
    assert len(rows) == 2 * 3 * 4 and {r["n"] for r in rows} == {"2"}
    assert {r["agent"] for r in rows} == {"tde-ogd", "lilac", "sac", "oracle"}
    curves = list(csv.DictReader((out / "fig7.csv").read_text().splitlines()))
    assert {r["agent"] for r in curves} == {"tde-ogd", "lilac", "slac", "lstm-sac", "sac", "oracle"}
    # fig4 and fig5 share the tde-ogd runs: fig5 needs only te-ogd and tde.
    shared = plan(["fig5"], "smoke", out)["fig5"]["nav2d"]
    assert sum((r.out / "metrics.csv").is_file() for r in shared) == 6


def test_the_lead_table_says_an_unmeasured_claim_and_an_absolute_difference_where_the_base_holds_0():
    from nsrl.experiments.reproduce.claims import Figure
    from nsrl.experiments.reproduce.report import claim_rows, claims_markdown

    fig = Figure("figx", "a test figure", "bars", ("p",),
                 (gain("`b` over `a`", 10.0, "b", "a", [{"panel": "p"}]),
                  gain("`c` over `a`", 10.0, "c", "a", [{"panel": "p"}])))
    scores = [score("a", v, s) for s, v in enumerate([-1.0, 1.0, -0.5, 0.5])]  # its interval holds 0
    scores += [score("b", v + 2.0, s) for s, v in enumerate([-1.0, 1.0, -0.5, 0.5])]
    rows = claim_rows(fig, scores)
    assert rows[0]["n"] == 4 and rows[0]["diff"] == pytest.approx(2.0) and math.isnan(rows[0]["pct"])
    assert rows[1]["missing"] and rows[1]["verdict"].startswith("not measured: no finished runs of")
    md = claims_markdown("smoke", [("figx", rows, "written"), ("figy", None, "3 of 9 runs finished")])
    # P(b > a) over all 16 (b, a) pairs of runs: b = 1, 3, 1.5, 2.5 and a = -1, 1, -0.5, 0.5 (one tie).
    assert ("| [figx](figx.md) | `b` over `a` | +10% | +2.00 [2.00, 2.00] (absolute) | 0.97 [0.88, 1.00]"
            " | 4 of 4 | no percentage: the base's interval holds 0; the absolute difference is above 0"
            " |") in md
    assert "| [figx](figx.md) | `c` over `a` | +10% | - | - | 0 | not measured: no finished runs of" in md
    assert md.rstrip().endswith("- figy: 3 of 9 runs finished")


def test_pick_ignores_unscored_runs():
    s = [score("a", 1.0, 0), score("a", 5.0, 1)]
    s[1].scored = False
    assert pick(s, (("agent", "a"),)).tolist() == [1.0]
    assert np.isnan(claim_value(gain("a", 1.0, "a", "a", [{}]), s[:1])["pct_ci"][0])


@pytest.mark.parametrize("argv, message", [
    (["fig9", "--budget", "smoke"], "unknown figure 'fig9'"),
    (["fig5", "--budget", "huge"], "--budget must be one of smoke, small, full"),
    (["fig5", "--budget", "smoke", "--workers", "0"], "--workers must be at least 1"),
    (["fig5", "--budget", "smoke", "--configs", "/nonexistent"], "the paper's sweep files are not at"),
])
def test_bad_reproduce_input_is_one_line_and_exit_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "rep"
    assert main(["reproduce", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_a_missing_panel_file_is_named(tmp_path, capsys):
    (tmp_path / "smoke").mkdir()
    assert main(["reproduce", "fig5", "--budget", "smoke", "--out", str(tmp_path / "o"),
                 "--configs", str(tmp_path)]) == 2
    assert "fig5 has no smoke sweep file for its nav2d panel" in capsys.readouterr().err


def test_progress_counts_runs_and_draws_a_live_display():
    lines = []
    with Progress(total=5, done=1, todo=4, echo=lines.append) as p:
        p.started("a")
        p.started("b")
        p.finished("a", 0, "")
        assert lines[-1].startswith("sweep: 2/5 runs, 1 running, 0 failed, 2 left, ETA")
        p.finished("b", 1, "boom")
        assert "b failed twice: boom" in lines[-2]
        assert lines[-1].startswith("sweep: 3/5 runs, 0 running, 1 failed")
    stream = io.StringIO()
    with Progress(total=2, done=0, todo=2, echo=lines.append, live=True) as live:
        live.display._rich.console.file = stream
        live.started("run-x")
    text = stream.getvalue()
    assert "sweep" in text and "0/2" in text and "1 running, 0 failed, 1 left (run-x)" in text


SHIPPED = sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.toml"))


def test_the_results_sweep_files_are_there():
    assert len(SHIPPED) >= 5


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_the_shipped_sweep_files_of_the_results_expand(path, tmp_path):
    from nsrl.experiments.sweep import expand

    runs = expand(path, tmp_path)
    assert {"sac", "oracle"} <= {r.config.agent for r in runs}
    assert len({r.config.train.seed for r in runs}) == 3


def test_verdicts_where_the_base_holds_0_and_for_no_significant_degradation():
    near = [score("a", v, k) for k, v in enumerate([-0.4, 0.1, 0.5])] + [score("b", v, k) for k, v in
                                                                        enumerate([1.0, 1.1, 1.2])]
    claim = gain("b over a", 46.4, "b", "a", [{}])
    v = claim_value(claim, near)
    assert v["base_near_zero"] and math.isnan(v["pct"]) and v["diff"] == pytest.approx(1.033333)
    assert verdict(claim, v) == ("no percentage: the base's interval holds 0; the absolute difference is"
                                 " above 0")
    none = Claim("t", 0.0, "no significant drop", -1, ())
    assert verdict(none, {"pct_ci": [-5.0, 5.0], "min_seeds": 3}) == "no drop detected (n=3 seeds)"
    assert verdict(none, {"pct_ci": [-9.0, -5.0]}) == "a gain (no degradation)"
    assert verdict(Claim("t", None, "-", 1, ()), {"pct_ci": [1.0, 2.0]}) == "above 0"
    reference = Claim("t", None, "-", -1, ())  # a bound's drop, beside the paper's agents'
    assert verdict(reference, {"pct_ci": [1.0, 2.0]}) == "a drop"
    assert verdict(reference, {"pct_ci": [-2.0, -1.0]}) == "a gain (the score rises)"
    assert verdict(reference, {"pct_ci": [-2.0, 1.0]}) == "interval includes 0"


@pytest.mark.parametrize("fig", ["fig4", "fig8"])
def test_the_condition_figures_show_the_bounds_drops_beside_the_papers_agents(fig):
    claims = FIGURES[fig].claims
    for agent in ("sac", "oracle"):
        mine = [c for c in claims if c.text.startswith(f"`{agent}` (reference)")]
        assert len(mine) == 2 and all(c.paper is None and c.sign == -1 for c in mine)
    assert [c.paper for c in claims if "reference" not in c.text] == [
        {"fig4": 17.3, "fig8": 8.6}[fig], {"fig4": 62.1, "fig8": 12.28}[fig], 0.0, 0.0]


def test_figures_are_written_as_their_runs_end_and_a_failed_run_is_listed(tmp_path, monkeypatch):
    import nsrl.experiments.sweep.local as sweep_local

    out = tmp_path / "rep"
    fig7 = {r.out for r in plan(["fig7"], "smoke", out)["fig7"]["drone"]}
    seen = []

    def fake_train(run):
        deadline = time.time() + 5  # fig8's runs wait (a little) for fig7 to be written first
        while run.out not in fig7 and not (out / "fig7.md").is_file() and time.time() < deadline:
            time.sleep(0.05)
        seen.append((run.out in fig7, (out / "fig7.md").is_file()))
        if run.name == "agent-lilac_dynamics-low_uncertainty-low_seed-1":
            return 1, "boom"
        fake_finished_runs([run], lambda r: 1.0 + r.config.train.seed)
        return 0, ""

    monkeypatch.setattr(sweep_local, "train_once", fake_train)
    lines = []
    result = reproduce(["fig7", "fig8"], "smoke", out, workers=1, echo=lines.append)
    assert result["failed"] == 1 and sum(v.startswith("failed") for v in result["runs"].values()) == 1
    # fig7 was written while fig8's runs still went on, and not before its own runs had ended.
    assert all(written for in_fig7, written in seen if not in_fig7)
    assert not any(written for in_fig7, written in seen if in_fig7)
    md = (out / "fig8.md").read_text()
    assert "Not finished, so not scored: agent-lilac_dynamics-low_uncertainty-low_seed-1." in md
    lead = (out / "claims.md").read_text()  # rewritten as runs ended: fig7's claim is in, fig8 waits
    assert "| [fig7](fig7.md) | `tde-ogd` over `lilac` |" in lead and "- fig8: 47 of 48 runs finished" in lead
    assert "sweep: drone/agent-lilac_dynamics-low_uncertainty-low_seed-1 failed twice: boom" in lines
    assert all(" 0 left" not in ln or " 0 running" in ln or "1 running" in ln for ln in lines)
    # The folder now holds the smoke budget: another budget there is refused before anything runs.
    with pytest.raises(UsageError, match="holds the 'smoke' budget's figures"):
        reproduce(["fig7"], "small", out)


def test_a_configs_folder_with_some_figures_lists_only_those_in_the_lead_table(tmp_path):
    import shutil

    configs = tmp_path / "paper"
    (configs / "smoke").mkdir(parents=True)
    shutil.copy(CONFIG_DIR / "smoke" / "fig7_drone.toml", configs / "smoke")
    out = tmp_path / "rep"
    fake_finished_runs([r for rs in plan(["fig7"], "smoke", out, configs)["fig7"].values() for r in rs],
                       lambda r: 1.0 + r.config.train.seed)
    result = reproduce(["fig7"], "smoke", out, workers=1, config_dir=configs, echo=lambda *a: None)
    assert result["failed"] == 0
    lead = (out / "claims.md").read_text()
    assert "| [fig7](fig7.md) |" in lead and "fig4" not in lead and "fig3" not in lead


def test_a_sweep_file_that_grids_over_another_key_is_refused(tmp_path):
    import shutil

    configs = tmp_path / "paper"
    shutil.copytree(CONFIG_DIR / "smoke", configs / "smoke")
    path = configs / "smoke" / "fig5_nav2d.toml"
    path.write_text(path.read_text() + '"tde.paper" = [false, true]\n')
    with pytest.raises(UsageError, match=re.escape("grids over tde.paper")):
        plan(["fig5"], "smoke", tmp_path / "o", configs)


def test_dry_run_says_what_would_run_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "fig4", "fig5", "--budget", "small", "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("fig4 nav2d: 72 runs (0 done), 10000 steps, agents lilac, oracle, sac,"
                               " tde-ogd")
    assert lines[-1].startswith("90 distinct runs (figures share some), 90 to train")  # 72 + 27 - 9 shared
    assert not out.exists()


def test_dry_run_prices_the_runs_left_from_the_finished_runs_wall_times(tmp_path, capsys):
    """Each panel and agent's runs left times the median ``wall_s`` of its finished runs' ``end``
    records; a group none of whose runs has finished is counted but not priced."""
    from nsrl.experiments import provenance

    out = tmp_path / "rep"
    runs = plan(["fig8"], "smoke", out)["fig8"]["drone"]
    sac = [r for r in runs if r.config.agent == "sac"]
    assert len(sac) >= 4
    finished = sac[:3]
    fake_finished_runs(finished, lambda r: 1.0)
    for r, wall in zip(finished, (100.0, 900.0, 200.0), strict=True):
        provenance.record(r.out, "start")
        provenance.record(r.out, "end", step=r.config.train.steps, wall_s=wall)
    assert main(["reproduce", "fig8", "--budget", "smoke", "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    left = len(sac) - 3
    others = len(runs) - len(sac)
    panel = next(line for line in lines if line.startswith("  drone: "))
    assert f"sac {left} x 200 s" in panel  # the median, not the mean
    assert "oracle" in panel and "(none finished)" in panel
    assert lines[-1] == (f"about {left * 200 / 3600:.1f} core-hours left (an estimate: one core a run,"
                         f" TDE fits not counted; {others} runs not priced (no finished run of their group))")


def test_a_reproduce_folder_names_the_shipped_sweep_files_wherever_nsrl_is_installed(tmp_path):
    from nsrl.experiments.reproduce.plan import SHIPPED, configs_id

    assert configs_id(CONFIG_DIR) == SHIPPED
    linked = Path(__file__).resolve().parents[1] / "configs" / "paper"  # a checkout's link to them
    if linked.exists():
        assert configs_id(linked) == SHIPPED
    (tmp_path / "mine").mkdir()
    assert configs_id(tmp_path / "mine") == str((tmp_path / "mine").resolve())


def test_agents_trains_only_their_runs_now_seed_by_seed_and_the_rest_later(tmp_path, monkeypatch, capsys):
    """``--agents sac,oracle``: the bounds first. Their runs train seed by seed (so a campaign stopped
    anywhere holds whole seeds of each group); a figure waits for all its runs."""
    import nsrl.experiments.sweep.local as sweep_local

    out = tmp_path / "rep"
    trained = []

    def fake_train(run):
        trained.append((run.config.train.seed, run.config.agent))
        fake_finished_runs([run], lambda r: 1.0 + r.config.train.seed)
        return 0, ""

    monkeypatch.setattr(sweep_local, "train_once", fake_train)
    reproduce(["fig8"], "smoke", out, workers=1, agents=["sac", "oracle"], echo=lambda line: None)
    cells = len(plan(["fig8"], "smoke", out)["fig8"]["drone"]) // len(
        {r.config.agent for r in plan(["fig8"], "smoke", out)["fig8"]["drone"]})
    assert {a for _, a in trained} == {"sac", "oracle"} and len(trained) == 2 * cells
    assert [s for s, _ in trained] == sorted(s for s, _ in trained)  # seed by seed
    assert not (out / "fig8.md").exists()  # lilac's and tde-ogd's runs are still to come
    trained.clear()
    reproduce(["fig8"], "smoke", out, workers=1, echo=lambda line: None)
    assert "sac" not in {a for _, a in trained} and (out / "fig8.md").is_file()
    assert main(["reproduce", "fig8", "--budget", "smoke", "--out", str(out), "--agents", "sac,bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--agents sac,bogus: bogus not among these figures' agents" in err and len(err.splitlines()) == 1


def test_the_full_campaigns_paper_tde_sweep_is_fig4s_runs_but_the_paper_tde():
    from nsrl.experiments.config import read_settings
    from nsrl.experiments.sweep import expand

    root = Path(__file__).resolve().parents[1]
    paper = expand(root / "results" / "paper" / "full" / "paper_tde.sweep.toml", Path("/nonexistent"))
    fig4 = {r.name: r for r in expand(root / "configs" / "paper" / "full" / "fig4_nav2d.toml", Path("/x"))}
    assert sorted(r.config.train.seed for r in paper) == list(range(100, 110))
    for run in paper:
        ours = read_settings(fig4[run.name].config)  # nsrl's TDE, same agent, cell and seed
        theirs = read_settings(run.config)
        assert theirs["tde"].pop("paper") is True and ours["tde"].pop("paper") is False
        assert theirs == ours
