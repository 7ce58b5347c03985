"""Physical validity of two-arm motion (mgtorch/datagen/validity.py on the two-arm scene): each arm measured on its
own joints and its own contact with the table, against MuJoCo's own data read at every physics step; the limit an
arm went past named with the arm; two-arm generation reporting and enforcing it; the command line measuring a
two-arm file from its stored states."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.datagen.validity import (
    LIMIT_TOLERANCE,
    SPEED_LIMITS,
    TABLE_FORCE_LIMIT,
    TORQUE_LIMITS,
    ValidityProbe,
    main,
    measure_demo,
    measure_file,
)
from mgtorch.datagen.validity_record import ROBOT_BODIES
from mgtorch.envs.base import ARM_JOINTS
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.config import TaskConfig

ARMS = ("robot0", "robot1")
HOLD = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0], 2)  # both arms stay where they are, grippers open


class MujocoReference:
    """A monitor that reads MuJoCo's own data around every physics step, by name, with none of the probe's
    machinery (no buffers, no second step): each arm's |qvel| / speed limit before the step, |qfrc_actuator +
    qfrc_applied| / torque limit after it, and the normal force (mj_contactForce) of the step's contacts between
    the table and each arm's bodies, summed per arm. The probe it wraps steps the physics, so both see the same."""

    def __init__(self, env: BimanualEnv, probe: ValidityProbe) -> None:
        m = env.model
        self.env, self.probe = env, probe
        self.dofs = {arm: [m.joint(f"{arm}_{j}").dofadr[0] for j in ARM_JOINTS] for arm in ARMS}
        self.speed = {arm: np.zeros(7) for arm in ARMS}
        self.torque = {arm: np.zeros(7) for arm in ARMS}
        self.table_force = dict.fromkeys(ARMS, 0.0)
        self.table_steps = dict.fromkeys(ARMS, 0)
        self.deepest = 0.0
        self._force = np.zeros(6)

    def _arm_against_table(self, geoms: np.ndarray) -> str | None:
        m = self.env.model
        names = [m.geom(int(g)).name for g in geoms]
        if "table" not in names:
            return None
        body = m.body(m.geom_bodyid[int(geoms[1 - names.index("table")])]).name
        arm, _, link = body.partition("_")
        return arm if arm in ARMS and link in ROBOT_BODIES else None

    def run_steps(self, n: int) -> None:
        d = self.env.data
        for _ in range(n):
            for arm, dofs in self.dofs.items():
                self.speed[arm] = np.maximum(self.speed[arm], np.abs(d.qvel[dofs]) / SPEED_LIMITS)
            self.probe.run_steps(1)
            force = dict.fromkeys(ARMS, 0.0)
            touching = set()
            for i in range(d.ncon):
                self.deepest = max(self.deepest, -float(d.contact.dist[i]))
                arm = self._arm_against_table(d.contact.geom[i])
                if arm is not None:
                    mujoco.mj_contactForce(self.env.model, d, i, self._force)
                    force[arm] += self._force[0]
                    touching.add(arm)
            for arm, dofs in self.dofs.items():
                tau = np.abs(d.qfrc_actuator[dofs] + d.qfrc_applied[dofs]) / TORQUE_LIMITS
                self.torque[arm] = np.maximum(self.torque[arm], tau)
                self.table_force[arm] = max(self.table_force[arm], force[arm])
                self.table_steps[arm] += arm in touching


def _check_against(reference: MujocoReference, report: dict) -> None:
    for arm in ARMS:
        np.testing.assert_allclose(report["arms"][arm]["speed_ratio_max_per_joint"], reference.speed[arm],
                                   rtol=1e-12, atol=0)
        np.testing.assert_allclose(report["arms"][arm]["torque_ratio_max_per_joint"], reference.torque[arm],
                                   rtol=1e-12, atol=0)
        assert report["arms"][arm]["robot_table_force_max_n"] == reference.table_force[arm]
    assert report["robot_table_force_max_n"] == max(reference.table_force.values())
    assert report["penetration_max_m"] == reference.deepest


def test_robot1_pressing_its_fingers_into_the_table_is_caught_and_named() -> None:
    env = BimanualEnv(task="two_arm_lift_tray")
    env.reset(seed=0)
    T = env.eef_poses()
    probe = ValidityProbe(env)
    reference = env.monitor = MujocoReference(env, probe)
    beside = T[1, :3, 3] + [0.0, 0.2, 0.0]  # robot1's hand beside the tray, on its own side, then into the table
    for target in [beside] * 10 + [beside + [0.0, 0.0, -0.35]] * 20:
        T[1, :3, 3] = target
        env.act_targets(T, np.array([-1.0, -1.0]))
    env.monitor = None
    v = probe.result()
    report = v.report()
    assert v.num_steps == 30 * env.n_substeps > ValidityProbe.CAPACITY  # several buffers
    assert reference.table_force["robot1"] > TABLE_FORCE_LIMIT and reference.table_force["robot0"] == 0.0
    _check_against(reference, report)
    assert v.arms["robot1"].table_contact_steps == reference.table_steps["robot1"] > 100
    assert v.arms["robot0"].table_contact_steps == 0 == reference.table_steps["robot0"]
    assert report["arms"]["robot1"]["robot_table_penetration_max_m"] > 0
    assert "robot1/table_force" in v.limits_exceeded()
    assert not [limit for limit in v.limits_exceeded() if limit.startswith("robot0/")]
    assert report["joints"] == [f"{arm}_{j}" for arm in ARMS for j in ARM_JOINTS]


def test_a_saturating_command_reaches_the_torque_limits_of_both_arms_and_never_passes_them() -> None:
    """Far targets with the reference jumped there: MuJoCo's clamp (each joint's actuatorfrcrange) holds every arm
    joint at its limit, so the probe reads a ratio of exactly 1 on both arms and no torque over."""
    env = BimanualEnv(task="two_arm_lift_tray")
    env.reset(seed=1)
    T = env.eef_poses()
    T[0, :3, 3] += [0.4, -0.3, -0.3]
    T[1, :3, 3] += [0.4, 0.3, 0.3]
    probe = ValidityProbe(env)
    reference = MujocoReference(env, probe)
    for _ in range(4):
        for a, arm in enumerate(env.arms):
            arm.controller.set_target(env.data, T[a, :3, 3], T[a, :3, :3])
            arm.controller.place_reference(env.data)
        reference.run_steps(env.n_substeps)
    v = probe.result()
    report = v.report()
    _check_against(reference, report)
    for arm in ARMS:
        assert report["arms"][arm]["torque_ratio_max"] == pytest.approx(1.0, abs=1e-9)
        assert report["arms"][arm]["torque_over_fraction"] == 0.0
    assert not [limit for limit in v.limits_exceeded() if limit.endswith("/torque")]


@pytest.mark.parametrize(("arm", "joint", "what"), [("robot0", "joint4", "speed"), ("robot1", "joint2", "speed"),
                                                     ("robot1", "joint7", "joint_range")])
def test_one_arms_joint_past_its_limit_is_named_with_the_arm(arm: str, joint: str, what: str) -> None:
    env = BimanualEnv(task="two_arm_lift_tray")
    env.reset(seed=0)
    m, d = env.model, env.data
    j = ARM_JOINTS.index(joint)
    if what == "speed":
        d.qvel[m.joint(f"{arm}_{joint}").dofadr[0]] = 1.3 * SPEED_LIMITS[j]
    else:
        d.qpos[m.joint(f"{arm}_{joint}").qposadr[0]] = m.joint(f"{arm}_{joint}").range[1] + 0.01
    mujoco.mj_forward(m, d)
    state = env.get_state()
    v = measure_demo(env, state, HOLD[None], state[None])
    report = v.report()["arms"]
    other = ARMS[1 - ARMS.index(arm)]
    if what == "speed":  # the first physics step starts from the hand-built state
        assert report[arm]["speed_ratio_max_per_joint"][j] == pytest.approx(1.3, rel=1e-12)
        assert report[other]["speed_ratio_max"] < 1.0
    else:
        assert report[arm]["limit_violation_max_rad_per_joint"][j] == pytest.approx(0.01, abs=1e-12)
        assert 0.01 > LIMIT_TOLERANCE
        assert report[other]["limit_violation_max_rad"] == 0.0
    assert f"{arm}/{what}" in v.limits_exceeded()
    assert not [limit for limit in v.limits_exceeded() if limit.startswith(other)]


# --- generation and files ------------------------------------------------------------------------------------------
def _generate(source: Path, out: Path, **kwargs) -> dict:
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        return run_generation(GenerateConfig(task=TaskConfig("two_arm_lift_tray", "D0"), source=str(source),
                                             out=str(out), progress=False, **({"num_demos": 2} | kwargs)))
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def generated(tray_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-arm lift tray D0 run of 2 demos, physical validity on (the default)."""
    out = tmp_path_factory.mktemp("two_arm_validity") / "run"
    _generate(tray_source, out)
    return out


def test_two_arm_generation_reports_per_arm_what_re_simulating_its_file_measures(generated: Path) -> None:
    stats = json.loads((generated / "stats.json").read_text())
    report = stats["physical_validity"]
    assert report["num_demos"] == stats["num_success"] == 2
    assert report == measure_file(generated / "demo.hdf5").report()
    n_substeps = BimanualEnv(task="two_arm_lift_tray").n_substeps
    assert report["num_physics_steps"] == round(2 * stats["ep_length_mean"]) * n_substeps
    assert list(report["arms"]) == list(ARMS)
    for arm in ARMS:
        per_arm = report["arms"][arm]
        assert per_arm["joints"] == [f"{arm}_{j}" for j in ARM_JOINTS]
        assert per_arm["speed_ratio_max"] <= report["speed_ratio_max"]
        assert per_arm["robot_table_force_max_n"] <= report["robot_table_force_max_n"]
    assert report["speed_ratio_max"] == max(report["arms"][a]["speed_ratio_max"] for a in ARMS)


def test_the_command_line_measures_a_two_arm_file(generated: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "report.json"
    assert main([str(generated / "demo.hdf5"), "--demos", "1", "--out", str(path)]) == 0
    report = json.loads(path.read_text())
    assert json.loads(capsys.readouterr().out) == report
    assert report["num_demos"] == 1 and set(report["arms"]) == set(ARMS)


def test_a_resumed_two_arm_run_measures_the_demos_progress_does_not_cover(tray_source: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    _generate(tray_source, out, physical_validity=False)
    stats = _generate(tray_source, out, num_demos=3, resume=True)
    assert stats["physical_validity"]["num_demos"] == stats["num_success"] == 3
    assert stats["physical_validity"] == measure_file(out / "demo.hdf5").report()


def test_a_two_arm_success_past_the_limits_is_not_kept_and_is_counted_by_arm(tray_source: Path, tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """With joint-speed limits far below what the arms need, every success goes past them on both arms: none is
    kept, each counted under robot0/speed and robot1/speed; without rejection the same attempts are kept."""
    import mgtorch.datagen.validity as validity

    monkeypatch.setattr(validity, "SPEED_LIMITS", tuple(0.05 * v for v in SPEED_LIMITS))  # what the probe reads
    kept = _generate(tray_source, tmp_path / "kept", guarantee=False, reject_over_limits=False)
    rejected = _generate(tray_source, tmp_path / "rejected", guarantee=False)
    assert kept["num_success"] >= 1 and kept["num_over_limits"] == 0
    assert min(kept["physical_validity"]["arms"][a]["speed_ratio_max"] for a in ARMS) > 1.0
    assert rejected["num_success"] == 0 and rejected["num_demos_in_file"] == 0
    assert rejected["num_over_limits"] == kept["num_success"]
    assert rejected["over_limits"]["robot0/speed"] == rejected["over_limits"]["robot1/speed"] == kept["num_success"]

