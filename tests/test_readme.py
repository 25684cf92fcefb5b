"""Every code block of the README's quick start runs, as written but with small budgets: each
`nsrl` line through the CLI's entry point, the Python block through ``exec``."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import tomli_w
from conftest import nsrl

from nsrl.experiments.sweep.spec import read_sweep

ROOT = Path(__file__).resolve().parents[1]
SMALL_NETS = ["--set", "sac.hidden_sizes=[16, 16]", "--set", "sac.batch_size=16",
              "--set", "sac.learning_starts=50", "--threads", "1", "--eval-every", "0"]
TINY_FIT = ["--tasks", "2", "--transitions", "100", "--set", "gan_steps=5", "--set", "ae_steps=5",
            "--set", "ae_layers=[16]", "--set", "gen_layers=[16]", "--set", "disc_layers=[16]"]


def quick_start_blocks(lang: str) -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{lang}\n(.*?)```", section, flags=re.S)


def commands(block: str) -> list[list[str]]:
    """The block's shell commands: continuation lines joined, comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", block)
    return [shlex.split(line, comments=True) for line in joined.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def small(argv: list[str], tmp: Path) -> list[str]:
    """The command with a budget a test affords (and the sweep file cut down to it)."""
    sub = argv[0]
    if sub == "train" and "--resume" not in argv:
        i = argv.index("--steps")
        argv = [*argv[:i + 1], "300", *argv[i + 2:], *SMALL_NETS]
    elif sub == "tde" and argv[1] == "fit":
        argv = [*argv, *TINY_FIT]
    elif sub == "tde" and argv[1] == "probe":
        argv = [*argv, "--tasks", "4", "--folds", "2", "--transitions", "100", "--changing-steps", "200"]
    elif sub == "eval":
        argv = [*argv[:argv.index("--episodes") + 1], "2"]
    elif sub == "reproduce":
        argv = [*argv, "--dry-run"]
    elif sub == "sweep":
        spec, _ = read_sweep(ROOT / argv[1])  # its base config merged in
        spec["train"].update(steps=300, eval_every=0, threads=1)
        spec["env"]["kwargs"] = {"max_steps": 100}  # episodes that end within 300 steps, to score
        spec["sac"] = {"hidden_sizes": [16, 16], "batch_size": 16, "learning_starts": 50}
        spec["grid"] = {"agent": ["sac", "oracle"], "train.seed": [10]}
        (tmp / argv[1]).parent.mkdir(parents=True, exist_ok=True)
        (tmp / argv[1]).write_text(tomli_w.dumps(spec))
        argv = [*argv, "--workers", "1"]
    return argv


def test_the_quick_start_shell_block_runs(tmp_path, monkeypatch, sweep_in_process):
    monkeypatch.chdir(tmp_path)
    (block,) = quick_start_blocks("bash")
    ran = []
    for argv in commands(block):
        if argv[0] == "source":
            continue
        assert argv[0] == "nsrl", argv
        p = nsrl(*small(argv[1:], tmp_path), check=False)
        assert p.returncode == 0, (argv, p.stderr[-2000:])
        ran.append(argv[1])
    assert ran.count("train") == 5 and {"eval", "tde", "plot", "sweep", "aggregate", "reproduce"} <= set(ran)
    assert (tmp_path / "curves.png").is_file() and (tmp_path / "runs" / "sweep").is_dir()
    assert (tmp_path / "runs" / "nav-sac" / "seed-4" / "metrics.csv").is_file()  # the pack


def test_the_quick_start_python_block_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (block,) = quick_start_blocks("python")
    code = re.sub(r"steps=[\d_]+", "steps=300", block)
    code = code.replace("episodes=10", "episodes=2")
    assert code.count("steps=300") == 2, code
    exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "runs" / "nav" / "metrics.csv").is_file()
    assert (tmp_path / "runs" / "p" / "metrics.csv").is_file()
