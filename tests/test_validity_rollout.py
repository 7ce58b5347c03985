"""The rollout validity probe against the step-by-step one: the same physics, bit for bit, and the same
measurements, on generated attempts and on a press into the table; the validity sensors change no physics."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mgtorch.adapt.registry import adapter_from_config
from mgtorch.datagen.config import AdaptConfig, DatagenConfig
from mgtorch.datagen.runner import run_attempt
from mgtorch.datagen.source import load_source_demos
from mgtorch.datagen.validity import TABLE_FORCE_LIMIT, ValidityProbe
from mgtorch.datagen.validity_rollout import RolloutValidityProbe, make_probe
from mgtorch.envs.base import ARM_JOINTS, ROBOT_ROOT, TABLE_GEOM, ManipulationEnv
from mgtorch.envs.sensors import compile_with_sensors, sensor_columns


def test_the_validity_sensors_change_no_physics() -> None:
    """A task's MJCF compiled with the sensors and as it is step alike from random controls, and the torque
    sensors read MuJoCo's qfrc_actuator."""
    env = ManipulationEnv(task="square")
    xml = str(env.task.xml_file)
    plain, model = mujoco.MjModel.from_xml_path(xml), compile_with_sensors(xml, ARM_JOINTS, ROBOT_ROOT, TABLE_GEOM)
    assert sensor_columns(plain, ARM_JOINTS) is None and sensor_columns(env.model, ARM_JOINTS) is not None
    a, b = mujoco.MjData(model), mujoco.MjData(plain)
    rng = np.random.default_rng(0)
    for _ in range(500):
        a.ctrl[:] = b.ctrl[:] = rng.uniform(-0.3, 0.3, plain.nu)
        mujoco.mj_step(model, a)
        mujoco.mj_step(plain, b)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)
    tau = sensor_columns(model, ARM_JOINTS)["tau"]
    np.testing.assert_array_equal(a.sensordata[tau], a.qfrc_actuator[env.arm_dofs])
    assert np.abs(a.sensordata[tau]).max() > 1.0


def _attempts(env: ManipulationEnv, source: Path, probe_type: type, n: int) -> list:
    sources = load_source_demos(source, env.task)
    adapter = adapter_from_config(AdaptConfig(name="transform"))
    probe, out = probe_type(env), []
    for a in range(n):
        r = run_attempt(env, sources, adapter, DatagenConfig(), 0, a, probe)
        out.append((r.success, r.recorder.episode().states, probe.result()))
    return out


@pytest.mark.parametrize("task", ["stack", "square"])
def test_generated_attempts_measure_alike_either_way(task: str, request: pytest.FixtureRequest) -> None:
    source = request.getfixturevalue(f"{task}_source")
    env = ManipulationEnv(task=task)
    assert isinstance(make_probe(env), RolloutValidityProbe)
    slow, fast = _attempts(env, source, ValidityProbe, 3), _attempts(env, source, RolloutValidityProbe, 3)
    for (s_ok, s_states, s_v), (f_ok, f_states, f_v) in zip(slow, fast, strict=True):
        assert s_ok == f_ok
        np.testing.assert_array_equal(s_states, f_states)  # the same physics, bit for bit
        assert s_v == f_v  # every count, maximum and name
        assert f_v.num_steps == (len(f_states)) * env.n_substeps and f_v.penetration_max > 0
        assert f_v.penetration_max_geoms and max(f_v.speed.max_per_joint) > 0.01


def _press(probe_type: type) -> tuple:
    """The hand driven down 35 cm into the table beside the cubes (several probe buffers' worth of steps)."""
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    T = env.eef_pose()
    probe = env.monitor = probe_type(env)
    p = T[:3, 3] + [0.0, 0.2, 0.0]
    for target in [p] * 10 + [p + [0.0, 0.0, -0.35]] * 20:
        env.step_target(target, T[:3, :3], -1.0)
    env.monitor = None
    return env.get_state(), probe.result()


def test_a_press_into_the_table_measures_alike_either_way() -> None:
    s_state, s_v = _press(ValidityProbe)
    f_state, f_v = _press(RolloutValidityProbe)
    np.testing.assert_array_equal(s_state, f_state)
    assert f_v == s_v
    assert f_v.num_steps == 30 * 25 > RolloutValidityProbe.CAPACITY
    assert f_v.robot_table_contact_steps > 100 and f_v.robot_table_force_max > TABLE_FORCE_LIMIT
    assert "table_force" in f_v.limits_exceeded()


def test_a_model_without_the_sensors_gets_the_step_by_step_probe() -> None:
    env = ManipulationEnv(task="stack")
    env.model = mujoco.MjModel.from_xml_path(str(env.task.xml_file))
    env.data = mujoco.MjData(env.model)
    assert type(make_probe(env)) is ValidityProbe
    with pytest.raises(ValueError, match="validity sensors"):
        RolloutValidityProbe(env)
