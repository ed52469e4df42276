"""Progress in a log: one clean line, no carriage-return redraws."""

from __future__ import annotations

from dynamimic.progress import progress


def test_a_loop_logged_to_a_file_says_once_what_it_did(capsys):
    assert list(progress(range(5000), "inverse dynamics", "step", True)) == list(range(5000))
    err = capsys.readouterr().err
    assert "\r" not in err and err.count("\n") == 1
    assert err.startswith("inverse dynamics: 5000 steps in ")


def test_a_loop_not_shown_prints_nothing(capsys):
    assert sum(progress(range(10), "retarget", "frame", False)) == 45
    assert sum(progress(range(10), "retarget", "frame", None)) == 45   # (None: a terminal only)
    assert capsys.readouterr().err == ""
