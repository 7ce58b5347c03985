"""Quaternion observations stay continuous over an episode (`ManipulationEnv.observed_quat`)."""

from __future__ import annotations

import numpy as np
import pytest

from mgtorch.demos.record import run_actions
from mgtorch.demos.scripted import get_script
from mgtorch.envs.factory import make_env
from tests.layouts import OBJECT_OBS


@pytest.mark.parametrize("task", ["stack", "square"])
def test_quaternion_observations_are_continuous_over_a_demo(task: str) -> None:
    """Along a scripted demo (gripper down, turning to the object's yaw) no quaternion observation jumps
    between q and -q: a w >= 0 rule would, since the gripper-down orientation has w = 0."""
    env = make_env(task, "D0")
    layout = OBJECT_OBS[task][1]
    for seed in range(3):
        env.reset(seed=seed)
        rec, _ = run_actions(env, get_script(task)(env, np.random.default_rng([0, seed, 1])), env.task.horizon)
        series = {"eef": np.asarray(rec.obs["robot0_eef_quat"])}
        obj = np.asarray(rec.obs["object"])
        series |= {name: obj[:, iq:iq + 4] for name, (_, iq) in layout.items()}
        for name, q in series.items():
            steps = np.sum(q[1:] * q[:-1], axis=1)  # cos of half the rotation between steps
            assert steps.min() > 0.9, f"{task} seed {seed}: {name} quaternion jumps (dot {steps.min():.3f})"
        w_rule = np.where(series["eef"][:, 3:] < 0, -series["eef"], series["eef"])  # the old rule, for contrast
        assert np.sum(np.sum(w_rule[1:] * w_rule[:-1], axis=1) < 0) > 0, "the gripper never crossed w = 0"


def test_observed_quat_follows_the_last_sign_and_restarts_on_set_state() -> None:
    env = make_env("stack", "D0")
    env.reset(seed=0)
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    q = np.array([0.1, 0.0, 0.0, np.sqrt(1 - 0.01)])  # a turn of about 169 degrees about z, w > 0
    assert np.array_equal(env.observed_quat("probe", q, ref), q)  # first: on ref's side
    past = np.array([-0.1, 0.0, 0.0, np.sqrt(1 - 0.01)])  # turned on past 180 degrees: w < 0 ...
    np.testing.assert_array_equal(env.observed_quat("probe", past, ref), past)  # ... but continuous: kept
    np.testing.assert_array_equal(env.observed_quat("probe", -past, ref), past)  # the same rotation, same value
    env.set_state(env.get_state())
    np.testing.assert_array_equal(env.observed_quat("probe", past, ref), -past)  # a new start: ref's side again
    obs = env.observation()
    np.testing.assert_array_equal(env.observation()["object"], obs["object"])  # observing twice changes nothing
