"""The Table 1 metrics (docs/semantics.md#metrics) on hand-made curves and frames with known answers."""

from __future__ import annotations

import doctest
import math

import numpy as np
import polars as pl
import pytest
from synthetic_episodes import config_frame, curve_frame

import ose_marl.atomic
import ose_marl.evaluation.metrics
from ose_marl.evaluation.intervals import wilson_interval
from ose_marl.evaluation.metrics import (
    acceleration_factor,
    convergence_episode,
    convergence_episodes,
    convergence_value,
    learning_curve,
    performance_index,
    run_excess,
    sr_per_pi_x100,
    success_rate,
    successful_runs,
)
from ose_marl.evaluation.summary import summarize
from ose_marl.tables import EXPERIMENT_SCHEMA, SUMMARY_SCHEMA

FINAL = 8  # episodes per run in the protocol fixture


def curve(values: list[float]) -> pl.DataFrame:
    return pl.DataFrame({"episode": list(range(1, len(values) + 1)), "mean_steps": values})


@pytest.fixture
def protocol_episodes() -> pl.DataFrame:
    """Five configurations, 2 runs x 8 episodes x 3 robots, deliberately out of Table 1 order.

    With last=3 (so y_c is the mean of episodes 6-8) and the default tolerances (band 1 step):

    - Q(lambda):        20 16 12 9 7 5 5 5  y_c 5, converges at 6, PI 15+11+7+4+2 = 39
    - OSE p=3:          20 12 6 5 5 5 5 5   y_c 5, converges at 3 (|6-5| = 1 is inside), PI 23,
                        acceleration 6/3 = 2; eliminated at the end: run 0 (2, 4, 0), run 1
                        (1, 1, 4), mean 12/6 = 2
    - OSE p=11:         same curve as the baseline, acceleration 1
    - SARSA(lambda):    20 10 6 6 6 6 6 6   y_c 6, converges at 3, PI 14+4 = 18
    - OSE-SARSA p=5:    20 6 6 6 6 6 6 6    y_c 6, converges at 2, PI 14, acceleration 1.5; in
                        run 1 robot_2 misses the goal in the final episode, so Sr = 1 of 2
    """
    slow = [20, 16, 12, 9, 7, 5, 5, 5]
    final_eliminated = [[2, 4, 0], [1, 1, 4]]
    eliminated = [[[0, 0, 0]] * (FINAL - 1) + [final_eliminated[run]] for run in range(2)]
    fast_q = config_frame(
        "OSE-Q(lambda) p=3",
        "q_lambda",
        3,
        [[[value] * 3 for value in [20, 12, 6, 5, 5, 5, 5, 5]] for _ in range(2)],
        eliminated=eliminated,
    )
    sarsa_variant = curve_frame(
        "OSE-SARSA(lambda) p=5", "sarsa_lambda", 5, [20, 6, 6, 6, 6, 6, 6, 6]
    ).with_columns(
        reached_goal=~(
            (pl.col("run") == 1) & (pl.col("episode") == FINAL) & (pl.col("robot") == "robot_2")
        )
    )
    return pl.concat(
        [
            sarsa_variant,
            curve_frame("OSE-Q(lambda) p=11", "q_lambda", 11, slow),
            curve_frame("SARSA(lambda)", "sarsa_lambda", None, [20, 10, 6, 6, 6, 6, 6, 6]),
            fast_q,
            curve_frame("Q(lambda)", "q_lambda", None, slow),
        ]
    )


def test_docstring_examples_hold() -> None:
    for module in (ose_marl.evaluation.metrics, ose_marl.atomic):
        result = doctest.testmod(module, raise_on_error=False)
        assert result.failed == 0, module.__name__
        assert result.attempted > 0, module.__name__


def test_learning_curve_averages_runs_and_robots_and_spreads_over_run_means() -> None:
    # Episode 1: run 0 robots (10, 20) -> run mean 15, run 1 (30, 40) -> 35; y_1 = 25.
    # std over run means (ddof 1) = sqrt(10^2 + 10^2) = 14.142; quartiles 15 + 20/4, 15 + 3*20/4.
    frame = config_frame("Q(lambda)", "q_lambda", None, [[[10, 20], [4, 4]], [[30, 40], [6, 6]]])
    result = learning_curve(frame)
    assert result.columns == [
        "episode",
        "mean_steps",
        "std_steps",
        "q25_steps",
        "q75_steps",
        "runs",
    ]
    assert result["episode"].to_list() == [1, 2]
    assert result["mean_steps"].to_list() == [25.0, 5.0]
    assert result["std_steps"].to_list() == pytest.approx([math.sqrt(200), math.sqrt(2)])
    assert result["q25_steps"].to_list() == [20.0, 4.5]
    assert result["q75_steps"].to_list() == [30.0, 5.5]
    assert result["runs"].to_list() == [2, 2]


def test_learning_curve_spread_is_null_with_a_single_run() -> None:
    result = learning_curve(config_frame("Q(lambda)", "q_lambda", None, [[[10, 20]]]))
    assert result["std_steps"].to_list() == [None]
    assert result["q25_steps"].to_list() == [15.0]


def test_learning_curve_refuses_several_configurations(protocol_episodes: pl.DataFrame) -> None:
    with pytest.raises(ValueError, match="one configuration.*'Q\\(lambda\\)'"):
        learning_curve(protocol_episodes)


def test_decreasing_curve_converges_where_it_enters_the_band() -> None:
    # y = 10 8 6 5 5 5 5 5 5 5 5 5 (K = 12). y_c = mean(6, 5 x 9) = 5.1; band = max(0.255, 1) = 1.
    # |6 - 5.1| = 0.9 is inside, |8 - 5.1| = 2.9 is not: convergence episode 3.
    # PI = 4.9 + 2.9 + 0.9 + 9 * (-0.1) = 7.8.
    values = [10.0, 8.0, 6.0] + [5.0] * 9
    assert convergence_value(curve(values)) == pytest.approx(5.1)
    assert convergence_episode(curve(values)) == 3
    assert performance_index(curve(values)) == pytest.approx(7.8)


def test_value_exactly_on_the_absolute_boundary_counts_as_settled() -> None:
    # last 2: y_c = 2, band = max(0.1, 1) = 1 and |3 - 2| = 1 exactly.
    assert convergence_episode(curve([5.0, 3.0, 2.0, 2.0]), last=2) == 2
    assert convergence_episode(curve([5.0, 3.0001, 2.0, 2.0]), last=2) == 3


def test_value_exactly_on_the_relative_boundary_counts_as_settled() -> None:
    # last 2: y_c = 100, band = max(0.05 * 100, 1) = 5 and |105 - 100| = 5 exactly.
    assert convergence_episode(curve([200.0, 105.0, 100.0, 100.0]), last=2) == 2
    assert convergence_episode(curve([200.0, 105.5, 100.0, 100.0]), last=2) == 3


def test_tolerances_are_parameters() -> None:
    values = [10.0, 8.0, 6.0] + [5.0] * 9  # y_c = 5.1
    assert convergence_episode(curve(values), abs_tol=3.0) == 2
    assert convergence_episode(curve(values), rel_tol=0.0, abs_tol=0.5) == 4


def test_curve_that_never_settles_gets_one_past_the_last_episode() -> None:
    # last 2: y_c = 5.5, band 1; the final y = 1 is 4.5 away, so no episode qualifies: K + 1.
    assert convergence_episode(curve([10.0, 10.0, 10.0, 1.0]), last=2) == 5


def test_flat_curve_converges_at_once_with_zero_performance_index() -> None:
    flat = curve([7.0] * 12)
    assert convergence_episode(flat) == 1
    assert performance_index(flat) == 0.0
    assert sr_per_pi_x100(400, performance_index(flat)) is None


def test_curve_shorter_than_the_window_uses_all_episodes() -> None:
    assert convergence_value(curve([6.0, 4.0])) == 5.0


def test_curve_order_does_not_matter() -> None:
    shuffled = pl.DataFrame({"episode": [3, 1, 2], "mean_steps": [5.0, 9.0, 5.0]})
    assert convergence_episode(shuffled, last=2) == 2
    assert performance_index(shuffled, last=2) == 4.0


def test_bad_window_and_tolerances_are_refused() -> None:
    with pytest.raises(ValueError, match="last must be >= 1"):
        convergence_value(curve([1.0]), last=0)
    with pytest.raises(ValueError, match="rel_tol=-0.1"):
        convergence_episode(curve([1.0]), rel_tol=-0.1)


def test_acceleration_is_baseline_over_variant() -> None:
    assert acceleration_factor(60, 41) == pytest.approx(1.4634, abs=1e-4)
    assert acceleration_factor(60, 60) == 1.0
    assert acceleration_factor(40, 80) == 0.5
    with pytest.raises(ValueError, match="variant_episode must be an episode number >= 1, got 0"):
        acceleration_factor(60, 0)


def test_a_run_counts_only_if_every_robot_reaches_the_goal_in_the_final_episode() -> None:
    goal = [[True, True]] * 3
    frame = config_frame(
        "Q(lambda)",
        "q_lambda",
        None,
        [[[5, 5]] * 3] * 3,
        reached_goal=[
            goal,
            # run 1: robot_1 succeeds in episodes 1 and 2 but fails in the final one.
            [[True, True], [True, True], [True, False]],
            # run 2: robot_0 fails in episode 2 only; the final episode is what counts.
            [[True, True], [False, True], [True, True]],
        ],
    )
    assert successful_runs(frame) == 2
    assert success_rate(frame) == pytest.approx(2 / 3)


def test_runs_of_different_lengths_are_refused() -> None:
    frame = config_frame("Q(lambda)", "q_lambda", None, [[[5], [5], [5]], [[5], [5]]])
    message = "1 run\\(s\\) end before episode 3 \\(run 1 ends at episode 2\\)"
    with pytest.raises(ValueError, match=message):
        successful_runs(frame)


def test_sr_per_pi_reproduces_the_papers_example() -> None:
    assert round(sr_per_pi_x100(400, 2852), 2) == 14.03  # 400 / 2852 x 100 = 14.025...
    assert sr_per_pi_x100(336, 2673.2) == pytest.approx(12.57, abs=0.005)


def test_sr_per_pi_is_undefined_when_the_performance_index_is_not_positive() -> None:
    assert sr_per_pi_x100(400, 0.0) is None
    assert sr_per_pi_x100(400, -12.5) is None


def test_summary_rows_follow_table_1_order(protocol_episodes: pl.DataFrame) -> None:
    summary = summarize(protocol_episodes, last=3)
    assert summary.schema == pl.Schema(SUMMARY_SCHEMA)
    assert summary["config"].to_list() == [
        "Q(lambda)",
        "OSE-Q(lambda) p=3",
        "OSE-Q(lambda) p=11",
        "SARSA(lambda)",
        "OSE-SARSA(lambda) p=5",
    ]
    assert summary["elimination_start"].to_list() == [None, 3, 11, None, 5]


def test_summary_values_match_the_hand_computed_table(protocol_episodes: pl.DataFrame) -> None:
    summary = summarize(protocol_episodes, last=3)
    rows = {row["config"]: row for row in summary.iter_rows(named=True)}
    expected = {
        # config: (convergence episode, acceleration, PI, Sr, final-episode eliminated per robot)
        "Q(lambda)": (6, 1.0, 39.0, 2, 0.0),
        "OSE-Q(lambda) p=3": (3, 2.0, 23.0, 2, 2.0),
        "OSE-Q(lambda) p=11": (6, 1.0, 39.0, 2, 0.0),
        "SARSA(lambda)": (3, 1.0, 18.0, 2, 0.0),
        "OSE-SARSA(lambda) p=5": (2, 1.5, 14.0, 1, 0.0),
    }
    for config, (episode, acceleration, performance, successful, eliminated) in expected.items():
        row = rows[config]
        assert row["runs"] == 2, config
        assert row["convergence_episode"] == episode, config
        assert row["acceleration"] == pytest.approx(acceleration), config
        assert row["performance_index"] == pytest.approx(performance), config
        assert row["successful_runs"] == successful, config
        assert row["success_rate"] == successful / 2, config
        assert row["sr_per_pi_x100"] == pytest.approx(successful / performance * 100), config
        assert row["eliminated_per_robot"] == eliminated, config
    assert rows["Q(lambda)"]["convergence_value"] == 5.0
    assert rows["Q(lambda)"]["final_steps"] == 5.0
    assert rows["SARSA(lambda)"]["final_steps"] == 6.0


def test_summary_without_a_baseline_leaves_acceleration_null(
    protocol_episodes: pl.DataFrame,
) -> None:
    without_sarsa_baseline = protocol_episodes.filter(pl.col("config") != "SARSA(lambda)")
    summary = summarize(without_sarsa_baseline, last=3)
    rows = {row["config"]: row for row in summary.iter_rows(named=True)}
    assert rows["OSE-SARSA(lambda) p=5"]["acceleration"] is None
    assert rows["OSE-Q(lambda) p=3"]["acceleration"] == 2.0


def test_summary_of_a_flat_configuration_has_null_sr_per_pi() -> None:
    summary = summarize(curve_frame("Q(lambda)", "q_lambda", None, [5] * 12))
    assert summary["performance_index"].to_list() == [0.0]
    assert summary["sr_per_pi_x100"].to_list() == [None]


def test_summary_refuses_a_frame_missing_columns(protocol_episodes: pl.DataFrame) -> None:
    with pytest.raises(ValueError, match="missing column\\(s\\) 'reached_goal', 'eliminated'"):
        summarize(protocol_episodes.drop("eliminated", "reached_goal"))


def test_summary_refuses_a_configuration_with_two_algorithms(
    protocol_episodes: pl.DataFrame,
) -> None:
    mixed = protocol_episodes.with_columns(
        algorithm=pl.when(pl.col("run") == 1).then(pl.lit("sarsa_lambda")).otherwise("algorithm")
    )
    with pytest.raises(ValueError, match="configuration 'OSE-Q\\(lambda\\) p=11' mixes"):
        summarize(mixed)


def test_summary_refuses_two_baselines_of_one_algorithm(protocol_episodes: pl.DataFrame) -> None:
    second = curve_frame("Q(lambda) again", "q_lambda", None, [9] * FINAL)
    with pytest.raises(ValueError, match="'q_lambda' has several baselines"):
        summarize(pl.concat([protocol_episodes, second]), last=3)


def test_episode_schema_is_the_documented_one() -> None:
    assert list(EXPERIMENT_SCHEMA) == [
        "config",
        "algorithm",
        "elimination_start",
        "baseline",
        "run",
        "seed",
        "episode",
        "robot",
        "steps",
        "return",
        "reached_goal",
        "bumps",
        "epsilon",
        "threshold",
        "eliminated",
        "insignificant",
        "shortest_path",
        "walled_off",
    ]


# -- docs/semantics.md#intervals: intervals and the paired excess metric ------------------------------------------


def test_wilson_interval_matches_the_formula() -> None:
    # p = 0.8, n = 10, z = 1.95996: centre (p + z^2/2n) / (1 + z^2/n) = 0.71674, half-width
    # z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n) = 0.22658.
    low, high = wilson_interval(8, 10, confidence=0.95)
    assert (low, high) == pytest.approx((0.71674 - 0.22658, 0.71674 + 0.22658), abs=2e-5)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_vectorised_convergence_episodes_equal_the_scalar_definition() -> None:
    rng = np.random.default_rng(3)
    curves = np.maximum(1.0, 400 * np.exp(-np.arange(40) / 6)[None, :] + rng.normal(0, 2, (50, 40)))
    curves[7, -1] = 900.0  # never settles: K + 1
    many = convergence_episodes(curves, rel_tol=0.05, abs_tol=1.0, last=10)
    for row, value in zip(curves, many, strict=True):
        curve = pl.DataFrame({"episode": range(1, 41), "mean_steps": row})
        assert value == convergence_episode(curve, rel_tol=0.05, abs_tol=1.0, last=10)
    assert many[7] == 41


def _excess_pair(variant_steps, baseline_steps, lengths):
    variant = config_frame("OSE-Q(lambda) p=1", "q_lambda", 1, variant_steps,
                           shortest_path=lengths, baseline="Q(lambda)")  # fmt: skip
    base = config_frame("Q(lambda)", "q_lambda", None, baseline_steps, shortest_path=lengths,
                        baseline="Q(lambda)")  # fmt: skip
    return summarize(pl.concat([base, variant]), last=1, window=2)


def test_excess_and_paired_difference_by_hand() -> None:
    lengths = [3, 5]
    # steps[run][episode][robot]; W = 2 of 3 episodes count.
    base = [[[5, 9], [3, 5], [3, 5]], [[7, 5], [4, 6], [3, 5]]]
    variant = [[[4, 9], [3, 5], [3, 5]], [[7, 5], [3, 5], [3, 5]]]
    summary = _excess_pair(variant, base, lengths)
    baseline, ose = summary.row(0, named=True), summary.row(1, named=True)
    # Baseline run excesses: run 0 (2 + 4 + 0 + 0) / 4 = 1.5, run 1 (4 + 0 + 1 + 1) / 4 = 1.5.
    assert baseline["excess_steps"] == pytest.approx(1.5)
    assert baseline["excess_steps_low"] == pytest.approx(1.5)  # both runs equal: no spread
    assert baseline["delta_excess"] is None
    # Variant: run 0 (1 + 4) / 4 = 1.25 (-0.25), run 1 (4 + 0) / 4 = 1.0 (-0.5): mean -0.375.
    assert ose["excess_steps"] == pytest.approx(1.125)
    assert ose["delta_excess"] == pytest.approx(-0.375)
    # Two runs: resamples are (-0.25, -0.25), (-0.5, -0.5) or a mix, so the mean lies in
    # [-0.5, -0.25] and both ends are reached.
    assert (ose["delta_excess_low"], ose["delta_excess_high"]) == pytest.approx((-0.5, -0.25))


def test_a_variant_equal_to_its_baseline_has_difference_zero_exactly() -> None:
    steps = [[[5, 9], [3, 5]], [[7, 5], [4, 6]], [[9, 9], [5, 5]]]
    summary = _excess_pair(steps, steps, [3, 5])
    ose = summary.row(1, named=True)
    assert (ose["delta_excess"], ose["delta_excess_low"], ose["delta_excess_high"]) == (0, 0, 0)


def test_the_same_input_gives_the_same_intervals() -> None:
    rng = np.random.default_rng(0)
    steps = rng.integers(3, 30, (20, 6, 2)).tolist()
    first, second = (_excess_pair(steps, steps, [3, 5]) for _ in range(2))
    assert first.equals(second)
    assert first["convergence_episode_low"].null_count() == 0


def test_no_difference_without_matching_seeds() -> None:
    lengths = [3, 5]
    base = config_frame("Q(lambda)", "q_lambda", None, [[[5, 5]], [[6, 6]]], shortest_path=lengths,
                        baseline="Q(lambda)").with_columns(pl.col("seed") + 7)  # fmt: skip
    variant = config_frame("OSE-Q(lambda) p=1", "q_lambda", 1, [[[5, 5]], [[6, 6]]],
                           shortest_path=lengths, baseline="Q(lambda)")  # fmt: skip
    summary = summarize(pl.concat([base, variant]), last=1)
    assert summary["delta_excess"].to_list() == [None, None]
    # ((5 - 3) + (5 - 5)) / 2 = 1 and ((6 - 3) + (6 - 5)) / 2 = 2: 1.5 on both sides.
    assert summary["excess_steps"].to_list() == [1.5, 1.5]


def test_configurations_are_split_into_slices_when_contiguous_and_partitioned_otherwise() -> None:
    from ose_marl.evaluation.summary import split_by_config

    contiguous = pl.DataFrame({"config": ["a", "a", "b", "b", "b", "c"], "x": [0, 1, 2, 3, 4, 5]})
    parts = split_by_config(contiguous)
    assert list(parts) == ["a", "b", "c"]
    assert {k: v["x"].to_list() for k, v in parts.items()} == {
        "a": [0, 1],
        "b": [2, 3, 4],
        "c": [5],
    }

    mixed = pl.DataFrame({"config": ["a", "b", "a", "c", "b"], "x": [0, 1, 2, 3, 4]})
    parts = split_by_config(mixed)
    assert {k: v["x"].to_list() for k, v in parts.items()} == {"a": [0, 2], "b": [1, 4], "c": [3]}


def _messy_table() -> pl.DataFrame:
    """Two configurations of 5 runs x 9 episodes x 3 robots: failed robots, a null
    reached_goal, eliminations, and walled_off filled on the final episode."""
    rng = np.random.default_rng(11)
    parts = []
    for label, start in (("Q(lambda)", None), ("OSE-Q(lambda) p=3", 3)):
        steps = rng.integers(6, 40, size=(5, 9, 3))
        steps[1, -1, 2] = 500  # a robot that failed in the final episode: run 1 fails
        frame = config_frame(
            label, "q_lambda", start, steps.tolist(), shortest_path=[5, 6, 7],
            eliminated=rng.integers(0, 4, size=(5, 9, 3)).tolist(), baseline="Q(lambda)",
        )  # fmt: skip
        final = pl.col("episode") == 9
        parts.append(
            frame.with_columns(
                reached_goal=pl.when((pl.col("run") == 3) & (pl.col("robot") == "robot_0") & final)
                .then(None)
                .otherwise(pl.col("reached_goal")),
                walled_off=pl.when(final).then(
                    (pl.col("run") == 2) & (pl.col("robot") == "robot_1")
                ),
            )
        )
    return pl.concat(parts)


def test_each_summary_column_is_what_the_row_wise_functions_give() -> None:
    # The summary sums each configuration's rows per (run, episode) once; its columns must be
    # the per-row definitions of the functions it replaced, to the last bit.
    table = _messy_table()
    summary = {row["config"]: row for row in summarize(table, last=3, window=4).to_dicts()}
    for label, rows in table.partition_by("config", as_dict=True).items():
        row, rows = summary[label[0]], rows.drop("config")
        curve = learning_curve(rows)
        assert row["convergence_value"] == convergence_value(curve, last=3)
        assert row["convergence_episode"] == convergence_episode(curve, last=3)
        assert row["performance_index"] == performance_index(curve, last=3)
        assert row["successful_runs"] == successful_runs(rows)
        final = rows.filter(pl.col("episode") == 9)
        assert row["eliminated_per_robot"] == final["eliminated"].cast(pl.Float64).mean()
        assert row["final_steps"] == final["steps"].cast(pl.Float64).mean()
        assert row["excess_steps"] == float(run_excess(rows, window=4)["excess"].mean())
        assert row["walled_runs"] == 1  # run 2's robot_1
    # By hand: run 1 failed (500 steps) and run 3 has a null, which counts as not reached.
    assert summary["Q(lambda)"]["successful_runs"] == 3


def test_the_summary_of_rows_out_of_order_is_the_summary_of_the_ordered_rows() -> None:
    # An experiment's rows come sorted by run and episode (summed by reshaping); any other
    # order takes a group-by: both must give the same summary.
    table = _messy_table()
    ordered = summarize(table, last=3, window=4)
    for seed in (1, 2):
        shuffled = table.sample(fraction=1.0, shuffle=True, seed=seed)
        assert summarize(shuffled, last=3, window=4).equals(ordered)
    reversed_robots = table.sort(
        "config", "run", "episode", "robot", descending=[False] * 3 + [True]
    )
    assert summarize(reversed_robots, last=3, window=4).equals(ordered)


def test_summary_does_not_depend_on_the_order_of_the_rows() -> None:
    # Two configurations' rows interleaved take the partition path; the same rows in blocks the
    # slices: the summaries must be equal.
    rng = np.random.default_rng(0)
    steps = {name: rng.integers(10, 60, size=(4, 12, 2)).tolist() for name in ("base", "ose")}
    table = pl.concat(
        [
            config_frame("Q(lambda)", "q_lambda", None, steps["base"], shortest_path=[8, 9]),
            config_frame("OSE-Q(lambda) p=1", "q_lambda", 1, steps["ose"], shortest_path=[8, 9]),
        ]
    )
    shuffled = table.sample(fraction=1.0, shuffle=True, seed=7)
    summary = summarize(table)
    assert summary["excess_steps"].null_count() == 0  # the excess columns were computed
    assert summarize(shuffled).equals(summary)


def test_a_curve_no_longer_than_the_convergence_window_has_pi_exactly_zero():
    """y_c is then the mean of every episode, so PI = sum(y_i - y_c) = 0; the sum in floats left
    a rounding error of either sign (about 1e-13 here, and 2.8e-17 for the second curve), which
    Sr / PI x 100 made 10^14 or left undefined, depending on its sign."""
    from ose_marl.evaluation.metrics import performance_index, sr_per_pi_x100

    for values in ([360.4, 352.67, 368.13], [0.1, 0.2, 0.7]):
        curve = pl.DataFrame({"episode": list(range(1, len(values) + 1)), "mean_steps": values})
        assert performance_index(curve, last=10) == 0.0
        assert performance_index(curve, last=len(values)) == 0.0
        assert sr_per_pi_x100(2, performance_index(curve, last=10)) is None
    # One episode more than the window: y_c = (8 + 6) / 2 = 7, PI = 3 + 1 - 1 = 3.
    curve = pl.DataFrame({"episode": [1, 2, 3], "mean_steps": [10.0, 8.0, 6.0]})
    assert performance_index(curve, last=2) == 3.0
