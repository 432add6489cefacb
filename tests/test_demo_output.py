"""The demo's progress display: redrawn in place on a terminal, plain lines at a slow rate into a file or a pipe
(a log of the run once held every spinner frame, joined by carriage returns)."""

from __future__ import annotations

from rlgp_bringup_scripts import demo


def test_into_a_pipe_progress_is_a_plain_line_per_period(capsys, monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(demo.time, "monotonic", lambda: clock[0])
    demo.end_progress()
    for tick in range(50):  # 5 s of updates at 10 Hz, then 15 s more
        demo.progress_line(f"{demo.SPINNER[tick % 4]} planning: level symbolic  {tick}")
        clock[0] += 0.1
    clock[0] += 15.0
    demo.progress_line("| planning: level path  50")
    out = capsys.readouterr().out
    assert "\r" not in out
    assert out.splitlines() == ["planning: level symbolic  0", "planning: level path  50"]
