"""Measurement averaging: ``measure(frames=N)`` on every robot and tracker averages N frames with
independent noise, so the noise of the mean falls as ``1 / sqrt(N)``, as on the bench."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import NonIdealities, SimulatedRobot
from tendonlab.robots.twin import DataTwin
from tendonlab.tracking import make_tracker
from tendonlab.tracking.natnet import NatNetTracker
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.natnet_server import NatNetServer
from tendonlab.virtual.tracker import SimulatedTracker

MODEL = ConstantCurvature()
SIGMA = 0.2  # mm per axis
#: Relative tolerance of a standard deviation estimated from 3 x 3000 draws (its own error ~0.8 %).
STD_RTOL = 0.05


def _std_of_means(measure, frames: int, samples: int = 3000) -> float:
    """The per-axis standard deviation (mm, pooled over x, y, z) of ``samples`` measurements."""
    tips = np.array([measure(frames) for _ in range(samples)])
    return float(np.sqrt(((tips - tips.mean(axis=0)) ** 2).sum(axis=0).sum() / (3 * (samples - 1))))


def _sim() -> SimulatedRobot:
    robot = SimulatedRobot(MODEL, NonIdealities(noise_std=SIGMA), seed=0)
    robot.home()
    robot.move([2.0, 0.0, 1.0])
    return robot


def _twin() -> DataTwin:
    actions = action_grid(3, 2.0, 10.0)
    twin = DataTwin(Dataset(actions, MODEL.forward(actions), {"source": "test grid"}), model=MODEL, noise_std=SIGMA, seed=0)
    twin.move([3.0, 0.0, 1.0])
    return twin


@pytest.mark.parametrize("make", [_sim, _twin], ids=["simulated robot", "data twin"])
def test_the_noise_of_an_n_frame_mean_falls_as_one_over_root_n(make):
    robot = make()
    assert robot.noise_std == SIGMA
    for frames in (1, 4, 16):
        std = _std_of_means(lambda n: robot.measure(frames=n), frames)
        assert std == pytest.approx(SIGMA / np.sqrt(frames), rel=STD_RTOL), frames
    # The mean is the true tip's, not biased by averaging.
    assert_allclose(np.mean([robot.measure(frames=16) for _ in range(500)], axis=0), robot.true_tip(), atol=0.01)


def test_the_simulated_tracker_averages_frames_with_their_own_noise():
    tracker = SimulatedTracker(_sim(), noise_std=SIGMA, seed=3)
    for frames in (1, 9):
        assert _std_of_means(lambda n: tracker.measure(frames=n), frames, samples=2000) == pytest.approx(
            SIGMA / np.sqrt(frames), rel=STD_RTOL
        )


def test_one_frame_is_the_default_and_draws_what_it_drew_before():
    a, b = _sim(), _sim()
    assert_allclose(a.measure(), b.measure(frames=1), atol=0)
    assert a.default_frames == 1 and make_robot("cc").noise_std == 0.0


@pytest.mark.parametrize("bad", [0, -2, 1.5, np.nan, True, "4"])
def test_bad_frame_counts_are_refused_naming_the_robot(bad):
    with pytest.raises(ValueError, match=r"measure on sim:structure1: frames must be a whole number of frames >= 1, got"):
        make_robot("sim:structure1", seed=0).measure(frames=bad)


class CountingSource:
    """A NatNet frame source whose tip x is the frame's own count, plus noise: the mean of N
    consecutive frames ends in .5 for even N, so a test sees that N separate frames were used."""

    def __init__(self, noise: float = 0.0) -> None:
        self.count = 0
        self.noise = noise
        self.rng = np.random.default_rng(0)
        self.lock = threading.Lock()

    def __call__(self):
        with self.lock:
            self.count += 1
            tip = np.array([float(self.count), 0.0, 100.0])
            if self.noise:
                tip = np.array([0.0, 0.0, 100.0]) + self.rng.normal(0.0, self.noise, 3)
            return tip, np.full((6, 3), np.nan)


def test_the_natnet_tracker_averages_separate_frames():
    server = NatNetServer(CountingSource(), port=0, frame_rate=400.0).start()
    try:
        with NatNetTracker("127.0.0.1", port=server.port, noise_std=0.1) as tracker:
            x = tracker.measure(frames=4)[0]
            assert abs(x - np.round(x)) == pytest.approx(0.5, abs=2e-3)  # four consecutive frame counts: k + 1.5
            x = tracker.measure(frames=1)[0]
            assert abs(x - np.round(x)) < 2e-3  # one frame count
            assert tracker.noise_std == 0.1 and tracker.default_frames == 1
    finally:
        server.stop()


def test_the_natnet_tracker_mean_of_noisy_frames_has_less_noise():
    server = NatNetServer(CountingSource(noise=0.5), port=0, frame_rate=1000.0).start()
    try:
        with NatNetTracker("127.0.0.1", port=server.port) as tracker:
            one = np.array([tracker.measure(frames=1) for _ in range(40)])
            sixteen = np.array([tracker.measure(frames=16) for _ in range(40)])
    finally:
        server.stop()
    ratio = one.std(axis=0).mean() / sixteen.std(axis=0).mean()
    assert 2.5 < ratio < 6.5, ratio  # sqrt(16) = 4; 40 samples estimate a std to ~11 %


def test_a_bench_robot_measures_through_its_tracker_with_its_noise():
    with VirtualBench("sim:structure1", seed=0, speed=None, frame_rate=500.0, keep_log=False) as bench:
        with make_robot(f"bench:{bench.url}", tracker=f"{bench.natnet_spec}?noise=0.1&average=2") as robot:
            robot.home()
            robot.move([2.0, 0.0, 0.0])
            assert robot.noise_std == 0.1 and robot.default_frames == 2
            tip = robot.measure(frames=8)
            assert np.linalg.norm(tip - bench.robot.true_tip()) < 0.3
    assert make_tracker("natnet:127.0.0.1?noise=0.25").noise_std == 0.25
