"""``nsrl aggregate``: groups from the configs, scores over a window, IQM, intervals, paired differences."""

import csv
import json

import numpy as np
import pytest
from conftest import nsrl

from nsrl.errors import UsageError
from nsrl.experiments.aggregate import aggregate, format_table, parse_window
from nsrl.experiments.config import RunConfig, dump_config
from nsrl.experiments.stats import interval, iqm


def fake_run(folder, agent, seed, returns, uncertainty="high", steps=300):
    """A run folder whose train episodes end at steps 100, 200, 300 with the given returns."""
    cfg = RunConfig(agent=agent)
    cfg.train.seed, cfg.train.steps, cfg.env.uncertainty = seed, steps, uncertainty
    folder.mkdir(parents=True)
    (folder / "config.toml").write_text(dump_config(cfg))
    with open(folder / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "episode", "return", "length", "phase", "wall_time"])
        for k, ret in enumerate(returns):
            w.writerow([100 * (k + 1), k, ret, 100, "train", k])
        w.writerow([300, 0, returns[-1] + 1, 100, "eval", 3])


def test_iqm_and_bootstrap():
    assert iqm(np.array([1.0, 2, 3])) == 2.0  # under 4 seeds nothing is cut
    assert iqm(np.array([100.0, 1, 2, 3, -50, 2, 2, 3])) == pytest.approx(np.mean([2, 2, 2, 3]))
    lo, hi = interval(np.array([1.0, 2, 3, 4]))
    assert 1 <= lo < 2.5 < hi <= 4
    assert all(np.isnan(interval(np.array([1.0]))))


def test_groups_scores_and_paired_differences(tmp_path):
    for seed, (a, b) in enumerate([(1.0, 3.0), (2.0, 3.0), (0.0, 4.0)]):
        fake_run(tmp_path / f"sac-s{seed}", "sac", seed, [-9, a, a])
        fake_run(tmp_path / f"oracle-s{seed}", "oracle", seed, [-9, b, b])
    fake_run(tmp_path / "low" / "sac-s0", "sac", 0, [-9, 7.0, 7.0], uncertainty="low")
    res = aggregate(tmp_path, paired=("sac", "oracle"))
    assert res["keys"] == ["agent", "env.uncertainty"]
    groups = {(g["agent"], g["env.uncertainty"]): g for g in res["groups"]}
    sac = groups[("sac", "high")]
    assert sac["n"] == 3 and sac["mean"] == pytest.approx(1.0)  # the last third: steps 200 and 300
    assert sac["ci95"][0] <= 1.0 <= sac["ci95"][1] and sac["eval"]["mean"] == pytest.approx(2.0)
    assert groups[("sac", "low")]["n"] == 1
    (pair,) = [p for p in res["paired"] if p["env.uncertainty"] == "high"]
    assert pair["n"] == 3 and pair["train"]["diff_mean"] == pytest.approx(np.mean([2.0, 1.0, 4.0]))
    assert pair["train"]["gain_pct"] == pytest.approx(100 * (10 / 3 - 1) / 1)
    assert pair["train"]["diffs"] == pytest.approx([2.0, 1.0, 4.0]) and pair["seeds"] == [0, 1, 2]
    assert sac["scores"] == pytest.approx([1.0, 2.0, 0.0]) and sac["seeds"] == [0, 1, 2]
    # sac's scores 1, 2, 0 give an interval from 0: the table gives no percentage of that base.
    assert pair["train"]["base_ci95"][0] == pytest.approx(0.0)
    assert "95% CI [1.00, 4.00], no percentage (sac's interval holds 0)" in format_table(res)
    # each pair's line counts the seeds where B is ahead and gives rliable's P(improvement)
    p_imp = pair["train"]["prob_improvement"]
    assert f"; oracle ahead on 3 of 3 seeds, P(improvement) {p_imp:.2f}" in format_table(res)
    both = aggregate(tmp_path, paired=[("sac", "oracle"), ("oracle", "sac")])["paired"]  # two pairs
    there = {(p["a"], p["b"]): p for p in both if p["env.uncertainty"] == "high"}
    assert there[("oracle", "sac")]["train"]["diffs"] == pytest.approx([-2.0, -1.0, -4.0])
    assert there[("sac", "oracle")]["train"]["diffs"] == pytest.approx([2.0, 1.0, 4.0])
    # A run still going (its latest checkpoint before the target) is found but not scored.
    (tmp_path / "sac-s2" / "checkpoints").mkdir()
    (tmp_path / "sac-s2" / "checkpoints" / "step_0000000200.pt").write_bytes(b"")
    def sac_high_of(res):
        return next(g for g in res["groups"] if g["agent"] == "sac" and g["env.uncertainty"] == "high")

    going = aggregate(tmp_path, paired=("sac", "oracle"))
    sac_high = sac_high_of(going)
    assert sac_high["n"] == 2 and sac_high["runs"] == 3 and sac_high["seeds"] == [0, 1]
    assert next(p for p in going["paired"] if p["env.uncertainty"] == "high")["seeds"] == [0, 1]
    (tmp_path / "sac-s2" / "checkpoints" / "step_0000000300.pt").write_bytes(b"")
    assert sac_high_of(aggregate(tmp_path))["n"] == 3
    # A run that has started (provenance.jsonl) but has no checkpoint yet is not scored either.
    import shutil

    shutil.rmtree(tmp_path / "sac-s2" / "checkpoints")
    (tmp_path / "sac-s2" / "provenance.jsonl").write_text("{}\n")
    assert sac_high_of(aggregate(tmp_path))["n"] == 2
    (tmp_path / "sac-s2" / "provenance.jsonl").unlink()  # copied files again: scored
    whole = aggregate(tmp_path, window=(0, 300))  # every episode
    sac_all = sac_high_of(whole)
    assert sac_all["mean"] == pytest.approx(np.mean([(-9 + 2 * a) / 3 for a in (1.0, 2.0, 0.0)]))


def test_cli_json_and_tidy_csv_and_errors(tmp_path):
    fake_run(tmp_path / "runs" / "a", "sac", 0, [1, 2, 3])
    fake_run(tmp_path / "runs" / "b", "sac", 1, [1, 2, 5])
    p = nsrl("aggregate", tmp_path / "runs", "--json", "--csv", tmp_path / "tidy.csv")
    out = json.loads(p.stdout)
    assert out["keys"] == [] and out["groups"][0]["n"] == 2 and out["groups"][0]["mean"] == pytest.approx(3.0)
    with open(tmp_path / "tidy.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["seed"] for r in rows} == {"0", "1"}
    for agent in ("sac", "oracle", "lilac"):
        fake_run(tmp_path / "three" / agent, agent, 0, [4, 4, 4])
    p = nsrl("aggregate", tmp_path / "three", "--json", "--paired", "sac:oracle", "--paired", "sac:lilac")
    assert [(q["a"], q["b"]) for q in json.loads(p.stdout)["paired"]] == [("sac", "oracle"), ("sac", "lilac")]
    for args, msg in [(["--window", "9:3"], "bad --window"), (["--paired", "sac"], "bad --paired"),
                      (["--paired", "sac:oracle"], "compares agents")]:
        p = nsrl("aggregate", tmp_path / "runs", *args, check=False)
        assert p.returncode == 2 and msg in p.stderr and len(p.stderr.splitlines()) == 1
    p = nsrl("aggregate", tmp_path / "empty", check=False)
    assert p.returncode == 2 and "not found" in p.stderr
    (tmp_path / "none").mkdir()
    with pytest.raises(UsageError, match="holds no runs"):
        aggregate(tmp_path / "none")
    assert parse_window(None) is None and parse_window("10:20") == (10, 20)


def test_runs_reached_through_links_count_once(tmp_path):
    """A folder of symbolic links to chosen runs aggregates just those; a link cycle ends."""
    for seed in range(3):
        fake_run(tmp_path / "all" / f"sac-s{seed}", "sac", seed, [-9, 1.0 + seed, 1.0 + seed])
    picked = tmp_path / "picked"
    picked.mkdir()
    for seed in (0, 2):
        (picked / f"sac-s{seed}").symlink_to(tmp_path / "all" / f"sac-s{seed}", target_is_directory=True)
    (picked / "loop").symlink_to(picked, target_is_directory=True)
    (group,) = aggregate(picked)["groups"]
    assert group["n"] == 2 and group["seeds"] == [0, 2]
    assert group["mean"] == pytest.approx(2.0)
    # Linked beside the real runs, each run still counts once.
    (tmp_path / "all" / "again").symlink_to(tmp_path / "all" / "sac-s1", target_is_directory=True)
    (group,) = aggregate(tmp_path / "all")["groups"]
    assert group["n"] == 3 and sorted(group["seeds"]) == [0, 1, 2]


def test_bookkeeping_keys_do_not_split_and_a_failed_pairing_says_what_splits(tmp_path):
    for seed in range(2):
        fake_run(tmp_path / f"sac-s{seed}", "sac", seed, [-9, 1.0, 1.0])
        fake_run(tmp_path / f"oracle-s{seed}", "oracle", seed, [-9, 2.0, 2.0])
    path = tmp_path / "oracle-s1" / "config.toml"
    path.write_text(path.read_text().replace("checkpoint_every = ", "checkpoint_every = 7"))
    res = aggregate(tmp_path, paired=("sac", "oracle"))
    assert res["keys"] == ["agent"] and res["paired"][0]["n"] == 2  # checkpoint_every splits nothing
    split = tmp_path / "split"
    fake_run(split / "sac-s0", "sac", 0, [-9, 1.0, 1.0], steps=300)
    fake_run(split / "oracle-s0", "oracle", 0, [-9, 2.0, 2.0], steps=600)
    with pytest.raises(UsageError, match=r"their runs differ in train.steps: 300 against 600"):
        aggregate(split, paired=("sac", "oracle"))


def test_pairs_by_a_config_key_across_several_folders(tmp_path):
    """``--paired KEY=A:B``: the runs whose KEY is B over those whose KEY is A, agent by agent and
    cell by cell, here with the two sides in two folders (the paper's TDE beside nsrl's)."""
    for seed, (ours, papers) in enumerate([(3.0, 1.0), (4.0, 3.5), (2.0, 2.5)]):
        fake_run(tmp_path / "grid" / f"tde-ogd-s{seed}", "tde-ogd", seed, [-9, ours, ours])
        fake_run(tmp_path / "grid" / f"sac-s{seed}", "sac", seed, [-9, 0.0, 0.0])
        paper = tmp_path / "paper" / f"tde-ogd-s{seed}"
        fake_run(paper, "tde-ogd", seed, [-9, papers, papers])
        path = paper / "config.toml"
        path.write_text(path.read_text().replace("paper = false", "paper = true"))
    assert "paper = false" in (tmp_path / "grid" / "tde-ogd-s0" / "config.toml").read_text()
    res = aggregate([tmp_path / "paper", tmp_path / "grid", tmp_path / "grid"],
                    paired=("tde.paper", "false", "true"))
    assert res["keys"] == ["agent", "tde.paper"] and sum(g["runs"] for g in res["groups"]) == 9  # once each
    (pair,) = res["paired"]  # sac has no tde.paper: not a side
    assert pair["key"] == "tde.paper" and pair["agent"] == "tde-ogd" and pair["seeds"] == [0, 1, 2]
    assert pair["train"]["diffs"] == pytest.approx([-2.0, -0.5, 0.5])
    # Paired with sac (which has no tde.paper), each of tde-ogd's two groups is a row of its own.
    rows = aggregate([tmp_path / "paper", tmp_path / "grid"], paired=("sac", "tde-ogd"))["paired"]
    by_paper = {r["tde.paper (tde-ogd)"]: r["train"]["diffs"] for r in rows}
    assert by_paper == {False: pytest.approx([3.0, 4.0, 2.0]), True: pytest.approx([1.0, 3.5, 2.5])}
    assert rows[0]["runs"]["a"][0].endswith("sac-s0")  # the runs each difference comes from
    p = nsrl("aggregate", tmp_path / "paper", tmp_path / "grid", "--paired", "tde.paper=false:true",
             "--paired", "sac:tde-ogd", "--csv", tmp_path / "tidy.csv")
    assert "tde.paper=true - tde.paper=false (agent=tde-ogd; seeds [0, 1, 2]):" in p.stdout
    assert "  train: -0.67 ± " in p.stdout and "tde-ogd - sac (" in p.stdout
    assert "-22.2%" in p.stdout  # of nsrl's mean 3, whose interval (over 3, 4, 2) excludes 0
    # Paired by another key, the two TDEs' groups pair only with their own kind.
    for seed in range(3):
        fake_run(tmp_path / "low" / f"grid-s{seed}", "tde-ogd", seed, [-9, 10.0, 10.0], uncertainty="low")
        fake_run(tmp_path / "low" / f"paper-s{seed}", "tde-ogd", seed, [-9, 20.0, 20.0], uncertainty="low")
        path = tmp_path / "low" / f"paper-s{seed}" / "config.toml"
        path.write_text(path.read_text().replace("paper = false", "paper = true"))
    rows = aggregate([tmp_path / "paper", tmp_path / "grid", tmp_path / "low"],
                     paired=("env.uncertainty", "low", "high"))["paired"]
    drops = {r["tde.paper"]: r["train"]["diffs"] for r in rows}
    assert len(rows) == 2 and drops == {False: pytest.approx([-7.0, -6.0, -8.0]),
                                        True: pytest.approx([-19.0, -16.5, -17.5])}
    # A copied run folder is the same run twice: said, not counted twice.
    import shutil

    shutil.copytree(tmp_path / "grid" / "sac-s0", tmp_path / "copy" / "sac-s0")
    with pytest.raises(UsageError, match="are runs of the same settings and seed 0"):
        aggregate([tmp_path / "grid", tmp_path / "copy"])
    for args, msg in [(["--paired", "tde.paper=false:maybe"], "no runs of tde.paper = maybe here"),
                      (["--paired", "env.dynamics=low:high"], "env.dynamics does not take two values"),
                      (["--paired", "=false:true"], "bad --paired")]:
        p = nsrl("aggregate", tmp_path / "paper", tmp_path / "grid", *args, check=False)
        assert p.returncode == 2 and msg in p.stderr and len(p.stderr.splitlines()) == 1, p.stderr
    # As a table, each row shows every setting any row of its pair has: sac's rows (no tde.paper)
    # beside tde-ogd's two, by uncertainty.
    from nsrl.experiments.aggregate import format_paired_tables

    for seed in range(3):
        fake_run(tmp_path / "low" / f"sac-s{seed}", "sac", seed, [-9, 1.0, 1.0], uncertainty="low")
    res = aggregate([tmp_path / "grid", tmp_path / "low", tmp_path / "paper"],
                    paired=("env.uncertainty", "low", "high"))
    lines = format_paired_tables(res).splitlines()
    assert lines[2].startswith("| agent | tde.paper | seeds | env.uncertainty=high - env.uncertainty=low")
    firsts = sorted(line.split(" | ")[:2] for line in lines[4:])
    assert firsts == [["| sac", "-"], ["| tde-ogd", "False"], ["| tde-ogd", "True"]]


def test_seeds_pick_runs_and_pairs_print_as_tables_with_a_verdict(tmp_path):
    from nsrl.experiments.aggregate import format_paired_tables, verdict

    for seed, (a, b, c) in enumerate([(1.0, 3.0, 1.5), (2.0, 3.0, 1.0), (0.0, 4.0, 0.5), (1.0, 5.0, 1.0),
                                            (1.0, 2.0, 1.0)]):
        fake_run(tmp_path / f"sac-s{seed}", "sac", seed, [-9, a, a])
        fake_run(tmp_path / f"oracle-s{seed}", "oracle", seed, [-9, b, b])
        fake_run(tmp_path / f"lilac-s{seed}", "lilac", seed, [-9, c, c])
    held = aggregate(tmp_path, paired=("sac", "oracle"), seeds=[2, 3])
    assert {g["agent"]: g["seeds"] for g in held["groups"]} == {a: [2, 3] for a in ("sac", "oracle", "lilac")}
    assert held["paired"][0]["train"]["diffs"] == pytest.approx([4.0, 4.0])
    with pytest.raises(UsageError, match=r"no runs of seeds \[7\] under .*; the seeds here: 0, 1, 2, 3, 4"):
        aggregate(tmp_path, seeds=[7])
    res = aggregate(tmp_path, paired=[("sac", "oracle"), ("sac", "lilac")])
    ahead, level = res["paired"]
    assert verdict(ahead) == "oracle ahead (interval above 0)"  # +2, +1, +4, +4, +1
    assert verdict(level) == "not told apart (interval holds 0)"  # +0.5, -1, +0.5, 0, 0
    flipped = aggregate(tmp_path, paired=("oracle", "sac"))["paired"][0]
    assert verdict(flipped) == "oracle ahead (interval below 0)"
    assert verdict(aggregate(tmp_path, paired=("sac", "oracle"), seeds=[0])["paired"][0]) == "too few seeds"
    assert verdict(held["paired"][0]) == "oracle ahead (interval above 0); a first look at 2 seeds"
    text = format_paired_tables(res)
    first, second = text.split("\n\n| ")[0], text.split("lilac - sac, paired by seed:")[1]
    assert first == "oracle - sac, paired by seed:"
    lo, hi = ahead["train"]["ci95"]
    p_imp = ahead["train"]["prob_improvement"]
    assert (f"| 0-4 (5) | +2.40 [{lo:+.2f}, {hi:+.2f}] | 5 of 5 | {p_imp:.2f} | +2.40 [" in text
            and "| oracle ahead (interval above 0) |" in text)
    assert "| 0-4 (5) | +0.00 [" in second and "| 2 of 5 |" in second
    out = nsrl("aggregate", tmp_path, "--paired", "sac:oracle", "--paired-table", "--seeds", "1,3").stdout
    assert out.startswith("oracle - sac, paired by seed:")
    assert "| 1,3 (2) | +2.50 [+1.00, +4.00] | 2 of 2 |" in out
    for args, msg in [(["--paired-table"], "give --paired A:B too"),
                      (["--paired", "sac:oracle", "--paired-table", "--json"], "not both"),
                      (["--seeds", "3-1"], "bad --seeds"), (["--seeds", "9"], "no runs of seeds [9]")]:
        p = nsrl("aggregate", tmp_path, *args, check=False)
        assert p.returncode == 2 and msg in p.stderr and len(p.stderr.splitlines()) == 1
