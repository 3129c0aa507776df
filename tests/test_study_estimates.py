"""Every study estimates its time and memory before it runs (ose_marl/studies/estimates.py): the
estimate is printed on stderr (one line) before the runs, and a study over the time limit is
refused in one line, writing nothing into --out, unless --yes."""

from __future__ import annotations

import contextlib

import pytest
from cli_run import run

from ose_marl.config import TrainConfig
from ose_marl.studies.estimates import (
    RATES,
    TIME_LIMIT,
    Estimate,
    check_estimate,
    config_work,
    duration,
    estimate,
)

SMALL = TrainConfig(map="open-4x4-r1-s0", episodes=10, max_cycles=20)


def test_a_run_is_every_robots_steps_and_a_pass_over_the_cells_per_episode():
    # 10 episodes x 1 robot x (20 steps + 16 cells) = 360; 3 robots on 5 x 5 cells: 3 x 25.
    assert config_work(SMALL) == 360
    three = TrainConfig(map="open-5x5-r3-s0", episodes=4, max_cycles=7)
    assert config_work(three) == 4 * 3 * (7 + 25)


def test_the_estimate_sums_the_phases_over_the_workers_that_can_be_busy():
    other = SMALL.override({"learner.algorithm": "sarsa_lambda"})
    found = estimate([[SMALL, other], [SMALL]], runs=3, workers=4, engine="fast")
    # (2 + 1) configurations x 3 runs x 360 = 3240 units; at most 6 tasks at once in a phase,
    # so all 4 workers; 3240 / (800,000 x 4) seconds.
    assert found.work == 3240 and found.workers == 4 and found.rate == RATES["fast"]
    assert found.seconds == pytest.approx(3240 / (800_000 * 4))
    assert found.memory > 0
    # One run of one configuration keeps one worker busy, whatever there are.
    alone = estimate([[SMALL]], runs=1, workers=8, engine="pettingzoo")
    assert alone.workers == 1 and alone.seconds == pytest.approx(360 / 25_000)


def test_over_the_limit_is_refused_unless_yes():
    big = Estimate(work=1e12, rate=8e5, workers=2, seconds=TIME_LIMIT + 1, memory=1e9)
    with pytest.raises(ValueError, match=r"^this study may take up to 24 h, more than the 24 h"):
        check_estimate(big, yes=False)
    check_estimate(big, yes=True)  # passes
    check_estimate(Estimate(1.0, 8e5, 1, TIME_LIMIT, 1.0), yes=False)  # at the limit: runs


def test_durations_read_as_people_say_them():
    assert [duration(s) for s in (0.5, 90, 3600, 86400, 3 * 86400)] == [
        "0.5 s", "1.5 min", "1 h", "24 h", "3 days",
    ]  # fmt: skip


#: Studies whose estimate is far over 24 h and whose memory fits: a long max_cycles (steps), or
#: a world of a million cells and 64 robots (its cells swept after every episode).
HUGE = {
    "experiment": ["experiment", "--runs", "2", "--episodes", "1000", "--max-cycles", "10000000",
                   "--algorithms", "q_lambda", "--elimination-starts", "none,1"],
    "table1": ["table1", "--runs", "2", "--episodes", "1000", "--max-cycles", "10000000"],
    "deadends": ["deadends", "--ladder", "maze-1000x1000-r64-s0", "--runs", "1"],
    "rules": ["rules", "--ladder", "maze-1000x1000-r64-s0", "--runs", "1"],
    "scaling": ["scaling", "--ladder", "open-1000x1000-r64-s1", "--runs", "2", "--reading",
                "spec"],
}  # fmt: skip


@pytest.mark.parametrize("command", sorted(HUGE))
def test_a_huge_study_is_refused_in_one_line_and_writes_nothing(command, tmp_path, capsys):
    out = tmp_path / "out"
    status, stdout, err = run([*HUGE[command], "--workers", "1", "--out", out], capsys)
    assert status == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith("ose-marl: error: this study may take up to ")
    assert "pass --yes to run it anyway" in err and "an upper bound" in err
    assert not out.exists()


# 2 configurations x 2 runs x 1000 episodes x 3 robots x (10^7 steps + 100 cells) = 1.2e11
# units at 800,000 per second: 42 h; table1's 14 configurations seven times that, 12 days.
@pytest.mark.parametrize(("command", "shown"), [("experiment", "42 h"), ("table1", "12 days")])
def test_with_yes_the_huge_study_passes_the_check(command, shown, tmp_path, capsys, monkeypatch):
    class Stop(Exception):
        pass

    def capture(checked, out):
        raise Stop  # the runs would begin here: nothing is run

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    monkeypatch.setattr("ose_marl.studies.runner.hold", lambda *a, **k: contextlib.nullcontext())
    with pytest.raises(Stop):  # past the check: the runs were about to begin
        run([*HUGE[command], "--workers", "1", "--out", tmp_path / "o", "--yes"], capsys)
    assert "error" not in capsys.readouterr().err
    # Without --yes, the same estimate refused.
    status, _, err = run([*HUGE[command], "--workers", "1", "--out", tmp_path / "p"], capsys)
    assert status == 2 and err.startswith(f"ose-marl: error: this study may take up to {shown},")


@pytest.mark.parametrize("command", ["deadends", "rules"])
def test_yes_reaches_the_ladder_studies(command, tmp_path, capsys, monkeypatch):
    class Stop(Exception):
        pass

    def capture(checked, out):
        raise Stop  # the runs would begin here: nothing is run

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    monkeypatch.setattr("ose_marl.studies.runner.hold", lambda *a, **k: contextlib.nullcontext())
    with pytest.raises(Stop):  # past the check: --yes lifted the limit
        run([*HUGE[command], "--workers", "1", "--out", tmp_path / "o", "--yes"], capsys)
    assert "error" not in capsys.readouterr().err


def test_the_estimate_is_printed_once_before_the_runs_of_a_long_study(tmp_path, capsys):
    # Up to 10^7 steps an episode make an estimate of 5 minutes (printed off a terminal too);
    # on the corridor every episode ends within a few steps, so the runs take no time.
    argv = ["experiment", "--runs", "2", "--episodes", "3", "--map", "corridor",
            "--max-cycles", "10000000", "--algorithms", "q_lambda", "--elimination-starts",
            "none,1", "--workers", "1", "--out", tmp_path / "e"]  # fmt: skip
    status, _, err = run(argv, capsys)
    assert status == 0, err
    # 2 configurations x 2 runs x 3 episodes x 2 robots x (10^7 + 24 cells) units, one worker.
    work = 2 * 2 * 3 * 2 * (10**7 + 3 * 8)
    (line,) = [line for line in err.splitlines() if "estimate" in line]
    assert line.startswith(f"ose-marl: estimate: at most {duration(work / 800_000)} of runs and ")
    assert (
        f"(an upper bound: {work:.3g} robot-steps and cells swept, at 8e+05 per second on "
        "each of 1 worker(s); episodes that end early take less)" in line
    )


def test_a_short_study_off_a_terminal_prints_no_estimate_and_a_refusal_stays_one_line(
    tmp_path, capsys
):
    argv = ["experiment", "--runs", "2", "--episodes", "3", "--map", "corridor",
            "--algorithms", "q_lambda", "--workers", "1", "--out", tmp_path / "e"]  # fmt: skip
    status, _, err = run(argv, capsys)
    assert status == 0 and "estimate" not in err
    (tmp_path / "e" / "notes.txt").write_text("mine")
    status, _, err = run(argv, capsys)  # not empty: refused before the estimate is told
    assert status == 2 and err.count("\n") == 1 and "estimate" not in err
