"""``nsrl.progress``: the one progress display (training, the TDE fit and sweeps share it)."""

import io

from nsrl.progress import Display, fmt_seconds


def test_plain_lines_name_the_count_the_detail_and_an_eta():
    lines = []
    with Display(echo=lines.append, live=False).task("fit", 100, unit="steps", lines=10) as task:
        for _ in range(100):
            task.advance(1, "loss 0.5")
    assert len(lines) == 10 and lines[0].startswith("fit: 10/100 steps, loss 0.5, ETA ")
    assert lines[-1].startswith("fit: 100/100 steps, loss 0.5, ETA 0s, ")
    assert lines[-1].endswith("so far")


def test_one_line_per_update_and_the_rate_counts_only_this_process():
    lines = []
    with Display(echo=lines.append, live=False).task("train", 1000, completed=600) as task:
        assert task.eta() is None and task.rate == 0
        task.update(700, "x")
        task.update(800)
        assert task.rate > 0 and task.eta() is not None
        task.update(900, lambda t: f"{t.completed - t.start} done here")  # after the count is set
    assert [ln.split(",")[0] for ln in lines] == ["train: 700/1000 steps", "train: 800/1000 steps",
                                                 "train: 900/1000 steps"]
    assert lines[2].startswith("train: 900/1000 steps, 300 done here, ETA")
    assert lines[1].startswith("train: 800/1000 steps, x, ETA")  # the detail stays until changed


def test_disabled_shows_nothing_and_a_live_display_draws_bars():
    lines = []
    display = Display(echo=lines.append, live=False, enabled=False)
    with display.task("quiet", 3) as task:
        task.advance(3)
    display.print("also quiet")
    assert lines == []
    stream = io.StringIO()
    display = Display(stream=stream, live=True)
    with display.task("tde cyclegan", 4) as task:
        task.advance(4, "d 0.5")
    with display.task("tde autoencoder", 2) as task:
        task.advance(2)
    text = stream.getvalue()
    assert "tde cyclegan" in text and "4/4" in text and "d 0.5" in text and "tde autoencoder" in text
    assert text.count("tde cyclegan") == 1  # a finished task is not drawn again with the next


def test_durations_read_as_seconds_minutes_or_hours():
    assert [fmt_seconds(s) for s in (None, 42, 600, 9000)] == ["-", "42s", "10 min", "2.5 h"]
