"""The rerun recorder: what a run writes, and that reading it back gives the run's own numbers."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal
from rerun.chunk import RrdReader
from short_run import SHORT

from envs.core import Cell
from ose_marl.config import TrainConfig
from ose_marl.recording import RunInfo
from ose_marl.training import train
from viz import (
    RecordingError,
    RunRecorder,
    load_recording,
    read_masks,
    read_metrics,
    read_run_config,
    read_values,
)
from viz.recorder import (
    APPLICATION_ID,
    ELIMINATED,
    ELIMINATED_OBSTACLE,
    insignificance_range,
    mask_image,
    value_range,
)

FREE, OBSTACLE, GOAL = Cell.FREE, Cell.OBSTACLE, Cell.GOAL

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).parent / "rerun"


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, check=False
    )


# --- a hand-made 3 x 4 world driven through the hooks -------------------------------------------

GRID = np.array(
    [[FREE, FREE, FREE, FREE], [FREE, OBSTACLE, OBSTACLE, FREE], [FREE, FREE, FREE, GOAL]],
    dtype=np.int8,
)
CONFIG = SHORT.to_dict()


def fake_info(run_name: str = "fake__q_lambda__p2__seed0") -> RunInfo:
    return RunInfo(
        run_name=run_name,
        config=CONFIG,
        agents=("robot_0", "robot_1"),
        grid=GRID,
        start_cells={"robot_0": 0, "robot_1": 3},
        map_text="0..1\n.##.\n...G\n",
        threshold_max=3.0 * math.exp(1.0 / 2),  # SHORT's I(2), its first sweep
    )


def fake_learner(eliminated: list[int], value: float) -> SimpleNamespace:
    mask = np.zeros(12, dtype=bool)
    mask[eliminated] = True
    values = np.full(12, value)
    return SimpleNamespace(
        values=lambda: values,
        insignificance=mask.astype(float) * 4.0,
        eliminated=mask,
        protected=np.zeros(12, dtype=bool),
        threshold=3.5,
        epsilon=0.25,
    )


def fake_row(episode: int, robot: str, steps: int) -> dict:
    return {
        "episode": episode, "robot": robot, "steps": steps, "return": -float(steps), "reached_goal": steps < 5,
        "bumps": 1, "epsilon": 0.25, "threshold": 3.5, "eliminated": episode - 1, "insignificant": episode,
    }  # fmt: skip


def drive_fake_run(recorder: RunRecorder, *, episodes: int = 3) -> None:
    recorder.on_run_start(fake_info())
    step = 0
    for k in range(1, episodes + 1):
        recorder.on_episode_start(k, {"robot_0": 0, "robot_1": 3})
        for cells in ({"robot_0": 4, "robot_1": 7}, {"robot_0": 8, "robot_1": 11}, {"robot_0": 9}):
            step += 1
            recorder.on_step(step, cells)
        learners = {
            "robot_0": fake_learner(list(range(k - 1)), -k),
            "robot_1": fake_learner([5], k),
        }
        rows = [fake_row(k, "robot_0", 3), fake_row(k, "robot_1", 2)]
        recorder.on_episode_end(k, learners, rows)
    recorder.on_run_end(True)


def test_mask_tells_eliminated_free_cells_from_eliminated_obstacles():
    eliminated = np.zeros(12, dtype=bool)
    eliminated[[0, 5, 11]] = True  # a free cell, an obstacle, the goal cell
    classes = mask_image(GRID, eliminated)
    assert classes[0, 0] == ELIMINATED
    assert classes[1, 1] == ELIMINATED_OBSTACLE
    assert classes[1, 2] == OBSTACLE
    assert classes[2, 3] == ELIMINATED
    assert classes[0, 1] == FREE


def test_colour_ranges_follow_the_config():
    assert value_range(CONFIG) == pytest.approx((-1.0 * (1 - 0.95**500) / 0.05, 10.0))
    assert insignificance_range(3.0 * np.exp(1.0 / 2)) == pytest.approx(
        (0.0, 3.0 * np.exp(1.0 / 2))
    )
    assert insignificance_range(None) == (0.0, 1.0)


def test_fake_run_reads_back_row_for_row(tmp_path: Path):
    path = tmp_path / "fake.rrd"
    recorder = RunRecorder(path)
    drive_fake_run(recorder)
    assert recorder.path == path
    assert verify(path).returncode == 0
    metrics = read_metrics(path)
    assert metrics.height == 6
    assert metrics.select("episode", "robot", "steps", "eliminated").rows() == [
        (1, "robot_0", 3, 0), (1, "robot_1", 2, 0), (2, "robot_0", 3, 1),
        (2, "robot_1", 2, 1), (3, "robot_0", 3, 2), (3, "robot_1", 2, 2),
    ]  # fmt: skip
    assert metrics["reached_goal"].to_list() == [True] * 6
    masks = read_masks(path)
    assert masks["robot_0"].shape == (3, 3, 4)
    assert masks["robot_0"][2].ravel().nonzero()[0].tolist() == [0, 1]
    assert masks["robot_1"][0].ravel().nonzero()[0].tolist() == [5]
    values = read_values(path)
    assert values["robot_0"][:, 0, 0].tolist() == [-1.0, -2.0, -3.0]
    assert load_recording(path).grid.tolist() == GRID.tolist()
    assert read_run_config(path) == CONFIG


def test_default_path_is_the_run_name_in_the_out_dir(tmp_path: Path):
    recorder = RunRecorder(out_dir=tmp_path / "recordings")
    assert recorder.path is None
    drive_fake_run(recorder, episodes=1)
    assert recorder.path == tmp_path / "recordings" / "fake__q_lambda__p2__seed0.rrd"
    assert recorder.path.stat().st_size > 0


def test_an_existing_recording_is_never_overwritten(tmp_path: Path):
    path = tmp_path / "taken.rrd"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"taken\.rrd already exists.*--force.*--out"):
        RunRecorder(path).on_run_start(fake_info())
    assert path.read_bytes() == b"precious"


def test_two_recorders_in_one_process_write_separate_files(tmp_path: Path):
    first, second = RunRecorder(tmp_path / "a.rrd"), RunRecorder(tmp_path / "b.rrd")
    first.on_run_start(fake_info("a"))
    drive_fake_run(second, episodes=2)
    first.on_run_end(False)
    assert read_metrics(tmp_path / "b.rrd").height == 4
    assert read_metrics(tmp_path / "a.rrd").height == 0
    assert load_recording(tmp_path / "a.rrd").completed is False
    assert load_recording(tmp_path / "b.rrd").run_name == "fake__q_lambda__p2__seed0"


def test_positions_are_sent_per_step_and_end_when_a_robot_leaves(tmp_path: Path):
    path = tmp_path / "steps.rrd"
    drive_fake_run(RunRecorder(path), episodes=1)
    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/world/robots/robot_1" and not chunk.is_static:
            batch = chunk.to_record_batch()
            rows += zip(
                batch.column("step").to_pylist(),
                batch.column("Points2D:positions").to_pylist(),
                strict=False,
            )
    # reset at step 0, then steps 1-2 on the grid, gone (empty) at step 3
    assert [(step, len(points)) for step, points in rows] == [(0, 1), (1, 1), (2, 1), (3, 0)]
    assert rows[0][1][0] == pytest.approx([3.5, 0.5])
    assert rows[2][1][0] == pytest.approx([3.5, 2.5])


def test_record_steps_off_sends_no_positions(tmp_path: Path):
    path = tmp_path / "nosteps.rrd"
    drive_fake_run(RunRecorder(path, record_steps=False), episodes=2)
    temporal = {c.entity_path for c in RrdReader(path).stream() if not c.is_static}
    assert not any(entity.startswith("/world/robots") for entity in temporal)
    assert read_metrics(path).height == 4


# --- a real short training run -----------------------------------------------------------------


def test_recording_verifies(recorded):
    path, _ = recorded
    assert path.exists()
    check = verify(path)
    assert check.returncode == 0, check.stderr


def test_metrics_equal_the_training_table(recorded):
    path, result = recorded
    metrics = read_metrics(path)
    assert metrics.group_by("episode", "robot").len()["len"].max() == 1
    assert metrics.height == SHORT.episodes * len(result.learners)
    assert_frame_equal(metrics, result.table)


def test_masks_grow_and_end_as_the_learners_masks(recorded):
    path, result = recorded
    masks = read_masks(path)
    assert set(masks) == set(result.learners)
    assert sum(int(learner.eliminated.sum()) for learner in result.learners.values()) > 0
    counts = read_metrics(path)
    for robot, learner in result.learners.items():
        history = masks[robot]  # (episodes, H, W)
        assert history.shape == (SHORT.episodes, 10, 10)
        assert np.array_equal(history[-1].ravel(), learner.eliminated)
        assert np.all(history[1:] >= history[:-1]), f"{robot}'s eliminated set shrank"
        per_episode = counts.filter(pl.col("robot") == robot)["eliminated"].to_list()
        assert history.reshape(SHORT.episodes, -1).sum(axis=1).tolist() == per_episode


def test_values_end_as_the_learners_values(recorded):
    path, result = recorded
    values = read_values(path)
    for robot, learner in result.learners.items():
        np.testing.assert_allclose(values[robot][-1].ravel(), learner.values(), rtol=1e-6)


def test_config_and_blueprint_are_embedded(recorded):
    path, _ = recorded
    assert read_run_config(path) == SHORT.to_dict()
    reader = RrdReader(path)
    assert [entry.application_id for entry in reader.blueprints()] == [APPLICATION_ID]
    blueprint = {chunk.entity_path for chunk in reader.stream(store=reader.blueprints()[0])}
    assert "/viewport" in blueprint
    assert "/time_panel" in blueprint


def test_killed_run_keeps_its_finished_episodes(tmp_path: Path):
    path = tmp_path / "killed.rrd"
    script = (
        "from ose_marl.config import TrainConfig; from ose_marl.training import train; "
        "from viz import RunRecorder; "
        f"train(TrainConfig(episodes=100_000), recorder=RunRecorder({str(path)!r}))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    writer = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, env=env)
    try:
        deadline = time.monotonic() + 60
        seen = 0
        while seen < 3 and time.monotonic() < deadline and writer.poll() is None:
            time.sleep(0.5)
            try:
                seen = read_metrics(path)["episode"].n_unique()
            except RecordingError:
                seen = 0  # not created yet, or a message is half written: try again
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait()
    assert seen >= 3, "the writer never put three episodes on disk"
    recording = load_recording(path)
    assert recording.completed is None and not recording.has_footer
    finished = recording.episodes
    assert len(finished) >= seen
    assert finished == list(range(1, len(finished) + 1))
    expected = train(TrainConfig(episodes=len(finished))).table
    assert_frame_equal(recording.metrics, expected)
    assert all(mask.shape == (len(finished), 10, 10) for mask in read_masks(path).values())
