"""The fast engine is the PettingZoo training loop, run for run (issue 5's equivalence check)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.learning.engine import run_batch
from ose_marl.learning.kernel import PREFETCH_ABOVE
from ose_marl.learning.training import train

SEEDS = (0, 1, 7)


def configs():
    for map_name in ("paper", "rooms"):
        for algorithm in ("q_lambda", "sarsa_lambda"):
            for elimination in (
                EliminationConfig(enabled=False),
                # Aggressive elimination so that states really are eliminated in 25 episodes.
                EliminationConfig(start=2, initial_threshold=2.0, threshold_warmup=0.5),
            ):
                yield pytest.param(
                    TrainConfig(
                        learner=LearnerConfig(algorithm=algorithm),
                        elimination=elimination,
                        episodes=25,
                        map=map_name,
                        max_cycles=200,
                    ),
                    id=f"{map_name}-{algorithm}-{'ose' if elimination.enabled else 'base'}",
                )


def readings():
    """Every reading of OSE switched on, one at a time, with aggressive elimination."""
    aggressive = {"start": 2, "initial_threshold": 2.0, "threshold_warmup": 0.5}
    switches = {
        "visited": {"counters": "visited"},
        "non-strict": {"minimum": "non-strict", "initial_threshold": 6.0},
        "exclude": {"eliminated_neighbours": "exclude"},
        "figure3": {"threshold_schedule": "figure3"},
        "protect-starts": {"protect_starts": True},
        "eight": {"connectivity": 8},
    }
    for name, switch in switches.items():
        for algorithm in ("q_lambda", "sarsa_lambda"):
            yield pytest.param(
                TrainConfig(
                    learner=LearnerConfig(algorithm=algorithm),
                    elimination=EliminationConfig(**{**aggressive, **switch}),
                    episodes=20,
                    max_cycles=200,
                ),
                id=f"{name}-{algorithm}",
            )


@pytest.mark.parametrize("config", [*configs(), *readings()])
def test_fast_engine_equals_the_pettingzoo_loop(config):
    batch = run_batch(config, SEEDS)
    frame = batch.table()
    for run, seed in enumerate(SEEDS):
        reference = train(config.with_seed(seed))
        ours = frame.filter(run=run).drop("run", "seed")
        assert ours.equals(reference.table), f"seed {seed}: per-episode tables differ"
        for i, learner in enumerate(reference.learners.values()):
            np.testing.assert_allclose(batch.q[run, i], learner.q, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(batch.eliminated_mask[run, i], learner.eliminated)


def test_equivalence_covers_elimination_and_failures():
    # Guard against a vacuous equivalence test: the OSE configurations above do eliminate.
    config = next(p.values[0] for p in configs() if p.values[0].elimination.enabled)
    batch = run_batch(config, SEEDS)
    assert batch.eliminated[:, -1].sum() > 0
    assert batch.reached[:, 0].any()


def test_thread_count_does_not_change_results():
    config = TrainConfig(
        elimination=EliminationConfig(start=2, initial_threshold=2.0, threshold_warmup=0.5),
        episodes=20,
    )
    one, two = run_batch(config, range(6), threads=1), run_batch(config, range(6), threads=2)
    assert one.table().equals(two.table())
    np.testing.assert_array_equal(one.q, two.q)
    with pytest.raises(ValueError, match="threads=0 is out of range"):
        run_batch(config, [0], threads=0)


def dead_end_switches():
    """Every switch of dead-end filling and the count bonus (docs/semantics.md#dead-end-filling, 5.1), on a maze where robots
    meet (three robots, so moves also fail against robots and the visited guard matters)."""
    aggressive = {"start": 2, "initial_threshold": 2.0, "threshold_warmup": 0.5}
    switches = {
        "dead-end": ({"rule": "dead_end"}, 0.0),
        "dead-end-step": ({"rule": "dead_end", "timing": "step"}, 0.0),
        "dead-end-k1-noguard": (
            {"rule": "dead_end", "closed_after": 1, "visited_guard": False},
            0.0,
        ),
        "dead-end-step-k1-noguard": (
            {"rule": "dead_end", "timing": "step", "closed_after": 1, "visited_guard": False},
            0.0,
        ),
        "both": ({"rule": "ose+dead_end", **aggressive}, 0.0),
        "both-step-bonus": ({"rule": "ose+dead_end", "timing": "step", **aggressive}, 1.0),
        "dead-end-bonus": ({"rule": "dead_end", "closed_after": 1}, 0.5),
        "ose-bonus": (aggressive, 1.0),
        "baseline-bonus": ({"enabled": False}, 1.0),
    }
    for name, (switch, bonus) in switches.items():
        for algorithm in ("q_lambda", "sarsa_lambda"):
            yield pytest.param(
                TrainConfig(
                    learner=LearnerConfig(algorithm=algorithm, exploration_bonus=bonus),
                    elimination=EliminationConfig(**switch),
                    episodes=12,
                    map="maze-9x9-r3-s0",
                    max_cycles=150,
                ),
                id=f"{name}-{algorithm}",
            )


def every_switch():
    """The full product rule x timing x guard x bonus x algorithm, with k = 1 (the most fills)
    and OSE aggressive where it runs."""
    aggressive = {"start": 2, "initial_threshold": 2.0, "threshold_warmup": 0.5}
    for rule in ("ose", "dead_end", "ose+dead_end"):
        for timing in ("episode", "step"):
            for guard in (True, False):
                for bonus in (0.0, 1.0):
                    for algorithm in ("q_lambda", "sarsa_lambda"):
                        # OSE alone reads none of the fill's switches (refused): run it once.
                        if rule == "ose" and (timing, guard) != ("episode", True):
                            continue
                        fill = {"timing": timing, "visited_guard": guard, "closed_after": 1}
                        elimination = EliminationConfig(
                            rule=rule, **(fill if rule != "ose" else {}),
                            **(aggressive if rule != "dead_end" else {}),
                        )  # fmt: skip
                        yield pytest.param(
                            TrainConfig(
                                learner=LearnerConfig(algorithm=algorithm, exploration_bonus=bonus),
                                elimination=elimination,
                                episodes=8,
                                map="maze-9x9-r3-s0",
                                max_cycles=120,
                            ),
                            id=f"{rule}-{timing}-{'guard' if guard else 'noguard'}-b{bonus:g}-"
                            f"{algorithm}",
                        )


@pytest.mark.parametrize("config", [*dead_end_switches(), *every_switch()])
def test_fast_engine_equals_the_pettingzoo_loop_with_dead_end_filling(config):
    batch = run_batch(config, SEEDS)
    frame = batch.table()
    for run, seed in enumerate(SEEDS):
        reference = train(config.with_seed(seed))
        ours = frame.filter(run=run).drop("run", "seed")
        assert ours.equals(reference.table), f"seed {seed}: per-episode tables differ"
        for i, learner in enumerate(reference.learners.values()):
            np.testing.assert_array_equal(batch.q[run, i], learner.q)
            np.testing.assert_array_equal(batch.eliminated_mask[run, i], learner.eliminated)
            np.testing.assert_array_equal(batch.eliminated_by[run, i], learner.eliminated_by)


def test_dead_end_equivalence_is_not_vacuous():
    # The dead-end configurations above do fill (and, with both rules, OSE eliminates too), and
    # the bonus changes the values.
    params = {p.id: p.values[0] for p in dead_end_switches()}
    filled = run_batch(params["dead-end-step-q_lambda"], SEEDS).eliminated_by
    assert (filled == 2).sum() > 0
    both = run_batch(params["both-q_lambda"], SEEDS).eliminated_by
    assert (both == 1).sum() > 0 and (both == 2).sum() > 0
    plain = params["baseline-bonus-q_lambda"]
    without = replace(plain, learner=replace(plain.learner, exploration_bonus=0.0))
    assert not np.array_equal(run_batch(plain, SEEDS).q, run_batch(without, SEEDS).q)


#: Eight robots on an 8 x 8 map: they block each other and leave the grid at different steps.
CROWDED = "random-8x8-r8-s2"


@pytest.mark.parametrize(
    "overrides",
    [
        {"elimination.enabled": False},
        {"elimination.enabled": False, "learner.algorithm": "sarsa_lambda"},
        {"elimination.enabled": False, "learner.exploration_bonus": 0.5},
        {"elimination.start": 2, "elimination.initial_threshold": 2.0},
        {"elimination.rule": "ose+dead_end", "elimination.timing": "step", "elimination.start": 2},
    ],
    ids=["q", "sarsa", "count-bonus", "ose", "ose+dead-end-step"],
)
def test_fast_engine_equals_the_pettingzoo_loop_when_robots_finish_apart(overrides):
    # The engine steps only the robots still on the grid, a list it compacts as robots finish;
    # the PettingZoo loop steps every live agent of the env. Both must agree step for step.
    config = TrainConfig().override(
        {"map": CROWDED, "episodes": 12, "max_cycles": 120, **overrides}
    )
    batch = run_batch(config, SEEDS)
    steps = batch.steps
    # Not vacuous: in most episodes the robots leave the grid at different steps, and some bump.
    assert (steps.max(axis=2) > steps.min(axis=2)).mean() > 0.5
    assert batch.tally[..., 2].sum() > 0  # BUMPS
    frame = batch.table()
    for run, seed in enumerate(SEEDS):
        reference = train(config.with_seed(seed))
        assert frame.filter(run=run).drop("run", "seed").equals(reference.table), f"seed {seed}"
        for i, learner in enumerate(reference.learners.values()):
            np.testing.assert_array_equal(batch.q[run, i], learner.q)
            np.testing.assert_array_equal(batch.final_eliminated[run, i], learner.eliminated)


#: Path-bound elimination's worlds by robots: alone, three robots that meet, eight that crowd.
PATH_BOUND_WORLDS = {1: "maze-9x9-r1-s0", 3: "maze-9x9-r3-s0", 8: CROWDED}


def path_bound_switches():
    """Path-bound elimination (docs/semantics.md#path-bound) with 1, 3 and 8 robots: both timings,
    with and without slack, beside dead-end filling and OSE, and the best walk protected from
    every rule; k = 1 where it runs with others, so that the records are often wrong."""
    aggressive = {"elimination.start": 2, "elimination.initial_threshold": 2.0}
    for robots, world in PATH_BOUND_WORLDS.items():
        cases = {
            f"{timing}-slack{slack}": {
                "elimination.path_bound.timing": timing,
                "elimination.path_bound.slack": slack,
            }
            for timing in ("episode", "step")
            for slack in (0, 2)
        }
        cases["with-dead-end-step"] = {
            "elimination.rule": "dead_end+path_bound",
            "elimination.timing": "step",
            "elimination.path_bound.timing": "step",
            "elimination.path_bound.closed_after": 1,
        }
        cases["with-ose"] = {"elimination.rule": "ose+path_bound", **aggressive}
        cases["all-protected-walk"] = {
            "elimination.rule": "ose+dead_end+path_bound",
            "elimination.protect_best_walk": True,
            "elimination.path_bound.timing": "step",
            "elimination.closed_after": 1,
            **aggressive,
        }
        cases["sarsa-noguard"] = {
            "learner.algorithm": "sarsa_lambda",
            "elimination.path_bound.visited_guard": False,
            "elimination.path_bound.closed_after": 1,
        }
        for name, overrides in cases.items():
            config = TrainConfig().override(
                {
                    "map": world,
                    "episodes": 12,
                    "max_cycles": 150,
                    "elimination.rule": "path_bound",
                    **overrides,
                }
            )
            yield pytest.param(config, id=f"r{robots}-{name}")


@pytest.mark.parametrize("config", list(path_bound_switches()))
def test_fast_engine_equals_the_pettingzoo_loop_with_path_bound(config):
    batch = run_batch(config, SEEDS)
    frame = batch.table()
    for run, seed in enumerate(SEEDS):
        reference = train(config.with_seed(seed))
        ours = frame.filter(run=run).drop("run", "seed")
        assert ours.equals(reference.table), f"seed {seed}: per-episode tables differ"
        for i, learner in enumerate(reference.learners.values()):
            np.testing.assert_array_equal(batch.q[run, i], learner.q)
            np.testing.assert_array_equal(batch.eliminated_mask[run, i], learner.eliminated)
            np.testing.assert_array_equal(batch.eliminated_by[run, i], learner.eliminated_by)


@pytest.mark.parametrize("robots", sorted(PATH_BOUND_WORLDS))
def test_path_bound_equivalence_is_not_vacuous(robots):
    # With every crowd the bound eliminates, and beside the other rules each rule does.
    params = {p.id: p.values[0] for p in path_bound_switches()}
    for name in ("episode-slack0", "step-slack2", "with-dead-end-step", "with-ose"):
        codes = run_batch(params[f"r{robots}-{name}"], SEEDS).eliminated_by
        assert (codes == 3).sum() > 0, name
    assert (run_batch(params[f"r{robots}-with-dead-end-step"], SEEDS).eliminated_by == 2).any()
    assert (run_batch(params[f"r{robots}-with-ose"], SEEDS).eliminated_by == 1).any()


#: A world whose Q tables (8 robots x 3,600 cells x 5 actions x 8 bytes) outgrow
#: ``kernel.PREFETCH_ABOVE``: the engine then prefetches the next step's rows and records.
PREFETCHED_WORLD = "random-60x60-r8-s1"


@pytest.mark.parametrize("rule", ["path_bound", "dead_end"])
def test_fast_engine_equals_the_pettingzoo_loop_where_it_prefetches(rule):
    timing = {"path_bound": "elimination.path_bound.timing", "dead_end": "elimination.timing"}
    config = TrainConfig().override(
        {
            "map": PREFETCHED_WORLD,
            "episodes": 4,
            "max_cycles": 2000,
            "elimination.rule": rule,
            timing[rule]: "step",
        }
    )
    world = config.map
    assert world.n_robots * world.height * world.width * 5 * 8 > PREFETCH_ABOVE
    seeds = (0, 7)
    batch = run_batch(config, seeds)
    code = 3 if rule == "path_bound" else 2
    assert (batch.eliminated_by == code).sum() > 0  # the rule eliminated: not vacuous
    frame = batch.table()
    for run, seed in enumerate(seeds):
        reference = train(config.with_seed(seed))
        assert frame.filter(run=run).drop("run", "seed").equals(reference.table)
        for i, learner in enumerate(reference.learners.values()):
            np.testing.assert_array_equal(batch.q[run, i], learner.q)
            np.testing.assert_array_equal(batch.eliminated_by[run, i], learner.eliminated_by)
