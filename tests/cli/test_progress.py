import io

from blurmeter.cli._progress import Progress


class FakeTty(io.StringIO):
    def isatty(self):
        return True


def test_non_tty_prints_one_final_line_with_counts():
    out = io.StringIO()
    with Progress(3, "batch", stream=out) as bar:
        bar.advance()
        bar.advance(failed=True)
        bar.advance()
    lines = out.getvalue().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("batch: 3/3 in ")
    assert "1 failed" in lines[0]


def test_tty_draws_bar_and_ends_with_newline():
    out = FakeTty()
    with Progress(4, "sim", stream=out, min_interval=0.0) as bar:
        for _ in range(4):
            bar.advance()
    text = out.getvalue()
    assert text.endswith("\n")
    last = text.rstrip("\n").split("\r")[-1]
    assert "4/4" in last and "#" * 30 in last


def test_disabled_progress_writes_nothing():
    out = FakeTty()
    with Progress(2, "x", stream=out, enabled=False) as bar:
        bar.advance()
        bar.advance()
    assert out.getvalue() == ""
    assert bar.done == 2
