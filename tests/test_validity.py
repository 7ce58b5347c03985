"""Physical validity: hand-built states give the ratios they were built with, the torques read from MuJoCo match
J^T F plus the applied torque in a static pose, generation and the file report the same numbers, and the command
line measures a file of ours and refuses one that is not."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from mgtorch.adapt.registry import adapter_from_config
from mgtorch.data.robomimic_io import Episode, write_dataset
from mgtorch.datagen.config import AdaptConfig, DatagenConfig, GenerateConfig
from mgtorch.datagen.generator import generate_attempt
from mgtorch.datagen.runner import attempt_seed, run_generation
from mgtorch.datagen.source import load_source_demos
from mgtorch.datagen.validity import (
    LIMIT_TOLERANCE,
    SPEED_LIMITS,
    TABLE_FORCE_LIMIT,
    TORQUE_LIMITS,
    PhysicalValidity,
    ValidityProbe,
    main,
    measure_demo,
    measure_file,
)
from mgtorch.envs.base import ARM_JOINTS, EnvConfig, ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.controller import ControllerConfig
from mgtorch.errors import DatasetError

REPO = Path(__file__).resolve().parents[1]
HOLD = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])  # stay where the hand is, gripper open


def _state_with(env: ManipulationEnv, joint: str, qpos: float | None = None, qvel: float | None = None
                ) -> np.ndarray:
    """The env's current state [S] with one arm joint's position or speed replaced."""
    m, d = env.model, env.data
    if qpos is not None:
        d.qpos[m.joint(joint).qposadr[0]] = qpos
    if qvel is not None:
        d.qvel[m.joint(joint).dofadr[0]] = qvel
    mujoco.mj_forward(m, d)
    return env.get_state()


def test_a_joint_speed_above_its_limit_is_reported_with_its_ratio() -> None:
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    state = _state_with(env, "joint7", qvel=1.5 * SPEED_LIMITS[6])
    v = measure_demo(env, state, HOLD[None], state[None])
    j7 = ARM_JOINTS.index("joint7")
    # the first physics step starts from the hand-built state; the controller only slows the wrist down after it
    assert v.speed.max_per_joint[j7] == pytest.approx(1.5, rel=1e-12)
    assert v.num_steps == env.n_substeps and v.speed.over_any >= 1 and v.speed.over_per_joint[j7] >= 1
    assert v.report()["speed_ratio_max"] == pytest.approx(1.5, rel=1e-12)
    assert v.report()["speed_over_fraction"] == v.speed.over_any / env.n_substeps


def test_a_joint_past_its_stop_is_reported_in_radians() -> None:
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    hi = env.model.joint("joint7").range[1]
    state = _state_with(env, "joint7", qpos=hi + 0.01)
    v = measure_demo(env, state, HOLD[None], state[None])
    j7 = ARM_JOINTS.index("joint7")
    assert v.limit.max_per_joint[j7] == pytest.approx(0.01, abs=1e-12)
    assert v.limit.over_per_joint[j7] >= 1 and 0.01 > LIMIT_TOLERANCE
    assert max(m for j, m in enumerate(v.limit.max_per_joint) if j != j7) == 0.0


def _static_pose(gravity: bool) -> tuple[ManipulationEnv, np.ndarray, np.ndarray]:
    """An env stepping physics once per control step (control_hz 500) without the null-space term, in a reset scene
    with every velocity zeroed and a known torque tau [7] (N m) in qfrc_applied; returns (env, state, tau)."""
    env = ManipulationEnv(EnvConfig(task="stack", control_hz=500, controller=ControllerConfig(kp_null=0.0)))
    if not gravity:
        env.model.opt.gravity[:] = 0.0
    env.reset(seed=0)
    tau = np.array([5.0, -4.0, 3.0, -2.0, 1.5, -1.0, 0.5])
    env.data.qvel[:] = 0.0
    env.data.qfrc_applied[:] = 0.0
    env.data.qfrc_applied[env.arm_dofs] = tau
    mujoco.mj_forward(env.model, env.data)
    return env, env.get_state(), tau


def _expected_drive(env: ManipulationEnv, dz: float, tau: np.ndarray) -> np.ndarray:
    """J_p^T F + tau [7] (N m): at zero velocity the Cartesian law pushes with F = kp (p* - p), the same gain on
    every axis, so F is kp dz along world z whatever the target frame's orientation."""
    jacp, jacr = np.zeros((3, env.model.nv)), np.zeros((3, env.model.nv))
    mujoco.mj_jacSite(env.model, env.data, jacp, jacr, env.site_id)
    force = np.array([0.0, 0.0, env.cfg.controller.kp_pos * dz])
    return jacp[:, env.arm_dofs].T @ force + tau


@pytest.mark.parametrize("gravity", [False, True])
def test_torque_ratio_matches_jacobian_transpose_force_plus_applied_torque(gravity: bool) -> None:
    env, state, tau = _static_pose(gravity)
    dz = 0.002  # m: the target 2 mm above the hand
    expected = _expected_drive(env, dz, tau)
    bias = env.data.qfrc_bias[env.arm_dofs].copy()  # at zero velocity: the arm's weight, which gravcomp holds
    action = HOLD.copy()
    action[2] = dz / env.cfg.controller.max_dpos
    v = measure_demo(env, state, action[None], state[None])
    assert v.num_steps == 1  # one physics step: the ratios are those of the state built above
    if not gravity:
        np.testing.assert_allclose(v.torque.max_per_joint, np.abs(expected) / TORQUE_LIMITS, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(v.torque_with_gravity.max_per_joint, v.torque.max_per_joint, rtol=0, atol=0)
    else:  # whether the model routes gravcomp through the actuators or not, the motor holds the weight too
        assert np.abs(bias).max() > 1.0
        np.testing.assert_allclose(v.torque_with_gravity.max_per_joint, np.abs(expected + bias) / TORQUE_LIMITS,
                                   rtol=1e-6, atol=1e-9)


def test_a_state_that_does_not_replay_is_refused() -> None:
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    state = env.get_state()
    wrong = state.copy()
    wrong[1] += 1e-9  # qpos[0]
    with pytest.raises(DatasetError, match="does not reproduce the stored state at step 1"):
        measure_demo(env, state, np.stack([HOLD, HOLD]), np.stack([state, wrong]))


def test_records_merge_and_survive_json() -> None:
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    fast = _state_with(env, "joint2", qvel=3.0)
    a = measure_demo(env, fast, HOLD[None], fast[None])
    env.reset(seed=1)
    still = env.get_state()
    b = measure_demo(env, still, HOLD[None], still[None])
    total = PhysicalValidity()
    total.merge(a)
    total.merge(b)
    assert (total.num_demos, total.num_steps) == (2, a.num_steps + b.num_steps)
    assert total.speed.max_per_joint == np.maximum(a.speed.max_per_joint, b.speed.max_per_joint).tolist()
    assert total.speed.over_any == a.speed.over_any + b.speed.over_any
    assert PhysicalValidity(**json.loads(json.dumps(asdict(total)))) == total


class _DirectTableForce:
    """A monitor around a probe that reads the robot-table normal force right after each step itself (the probe
    steps such steps again from their stored state to read it)."""

    def __init__(self, env: ManipulationEnv, probe: ValidityProbe) -> None:
        self.env, self.probe, self.force_max, self.contact_steps = env, probe, 0.0, 0
        self._force = np.zeros(6)

    def run_steps(self, n: int) -> None:
        m, d = self.env.model, self.env.data
        for _ in range(n):
            self.probe.run_steps(1)
            pairs = [i for i in range(d.ncon) if self.probe.robot_table[d.contact.geom1[i], d.contact.geom2[i]]]
            total = 0.0
            for i in pairs:
                mujoco.mj_contactForce(m, d, i, self._force)
                total += self._force[0]
            if pairs:
                self.force_max, self.contact_steps = max(self.force_max, total), self.contact_steps + 1


def test_table_forces_read_by_stepping_again_are_those_of_the_step() -> None:
    env = ManipulationEnv(task="stack")
    env.reset(seed=0)
    T = env.eef_pose()
    probe = ValidityProbe(env)
    direct = env.monitor = _DirectTableForce(env, probe)
    p = T[:3, 3] + [0.0, 0.2, 0.0]  # beside the cubes, then down into the table
    for target in [p] * 10 + [p + [0.0, 0.0, -0.35]] * 20:
        env.step_target(target, T[:3, :3], -1.0)
    env.monitor = None
    v = probe.result()
    assert v.num_steps == 30 * env.n_substeps > ValidityProbe.CAPACITY  # several buffers
    assert direct.contact_steps > 100 and v.robot_table_contact_steps == direct.contact_steps
    assert v.robot_table_force_max == direct.force_max > 0
    # pressed 35 cm into the table: far past the contact limit, and named by it (and by nothing else but joints)
    assert v.robot_table_force_max > TABLE_FORCE_LIMIT and "table_force" in v.limits_exceeded()


@pytest.mark.parametrize(("perturb", "method"), [("none", "transform"), ("dynamic", "dmp")])
def test_an_attempt_measured_while_it_runs_gives_what_re_simulating_its_demo_gives(demo_file: Path, perturb: str,
                                                                                    method: str) -> None:
    """What a worker keeps (a probe on the attempt as it runs) is what `measure_demo` gives for the demo it wrote
    (what `python -m mgtorch.datagen.validity` computes from the file), and measuring changes nothing."""
    env = ManipulationEnv(task="stack", perturb=perturb)
    sources = load_source_demos(demo_file, env.task)
    probe, replay = ValidityProbe(env), ManipulationEnv(task="stack", perturb=perturb)
    adapter = adapter_from_config(AdaptConfig(name=method))

    def attempt(a: int, monitor: ValidityProbe | None):
        env.reset(seed=attempt_seed(0, a))
        env.monitor = monitor
        try:
            return generate_attempt(env, sources, adapter, DatagenConfig(), np.random.default_rng([0, a, 7]))
        finally:
            env.monitor = None

    for a in range(6):  # every attempt, kept or not, until one is kept
        probe.reset()
        r = attempt(a, probe)
        during, ep = probe.result(), r.recorder.episode()
        unmeasured = attempt(a, None).recorder.episode()
        np.testing.assert_array_equal(ep.states, unmeasured.states)
        np.testing.assert_array_equal(ep.actions, unmeasured.actions)
        assert during == measure_demo(replay, ep.start_state, ep.actions, ep.states, env.perturb_dir)
        assert during.num_demos == 1 and during.num_steps == len(ep.actions) * env.n_substeps
        if r.success:
            return
    pytest.fail("none of 6 attempts was kept")


# --- generation and files ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def generated(demo_file: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two Stack D0 runs of 2 demos from the same source and seed: measured during generation, and not."""
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    runs = {}
    try:
        for measured in (True, False):
            out = tmp_path_factory.mktemp("validity") / f"run_{measured}"
            run_generation(GenerateConfig(task=TaskConfig("stack", "D0"), source=str(demo_file), num_demos=2,
                                          out=str(out), progress=False, physical_validity=measured))
            runs[str(measured)] = out
    finally:
        torch.set_num_threads(threads)
    return runs


def test_generation_reports_what_replaying_its_file_measures(generated: dict[str, Path]) -> None:
    stats = json.loads((generated["True"] / "stats.json").read_text())
    report = stats["physical_validity"]
    assert report["num_demos"] == stats["num_success"] == 2
    assert report == measure_file(generated["True"] / "demo.hdf5").report()
    assert report["num_physics_steps"] == round(2 * stats["ep_length_mean"]) * ManipulationEnv().n_substeps
    assert json.loads((generated["False"] / "stats.json").read_text())["physical_validity"] is None


def test_measuring_does_not_change_what_is_generated(generated: dict[str, Path]) -> None:
    import h5py

    with h5py.File(generated["True"] / "demo.hdf5") as a, h5py.File(generated["False"] / "demo.hdf5") as b:
        assert list(a["data"]) == list(b["data"])
        for name in a["data"]:
            np.testing.assert_array_equal(a[f"data/{name}/states"][()], b[f"data/{name}/states"][()])
            np.testing.assert_array_equal(a[f"data/{name}/actions"][()], b[f"data/{name}/actions"][()])


def test_resume_measures_the_demos_progress_does_not_cover(generated: dict[str, Path], demo_file: Path,
                                                           tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "run"
    shutil.copytree(generated["False"], out)  # 2 demos kept without measuring them
    threads = torch.get_num_threads()
    try:
        stats = run_generation(GenerateConfig(task=TaskConfig("stack", "D0"), source=str(demo_file), num_demos=3,
                                              out=str(out), progress=False, resume=True))
    finally:
        torch.set_num_threads(threads)
    assert stats["physical_validity"]["num_demos"] == stats["num_success"] == 3
    assert stats["physical_validity"] == measure_file(out / "demo.hdf5").report()


def test_command_line_writes_the_report(generated: dict[str, Path], tmp_path: Path) -> None:
    path = tmp_path / "validity.json"
    proc = subprocess.run([sys.executable, "-m", "mgtorch.datagen.validity", str(generated["True"] / "demo.hdf5"),
                           "--demos", "1", "--out", str(path)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(path.read_text())
    assert json.loads(proc.stdout) == report
    assert report["num_demos"] == 1
    for key in ("speed_over_fraction", "speed_ratio_max", "speed_ratio_max_per_joint", "torque_ratio_max",
                "torque_ratio_max_per_joint", "limit_violation_max_rad", "limit_violation_fraction",
                "penetration_max_m", "robot_table_penetration_max_m", "robot_table_force_max_n", "limits"):
        assert key in report, key
    assert report["limits"]["speed_rad_s"] == list(SPEED_LIMITS)


def test_a_file_that_is_not_ours_gets_one_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "robosuite.hdf5"
    T = 3
    ep = Episode(actions=np.zeros((T, 7)), states=np.zeros((T, 10)), obs={"robot0_eef_pos": np.zeros((T, 3))},
                 rewards=np.zeros(T), dones=np.array([0, 0, 1]))
    write_dataset(path, [ep], {"env_name": "Stack", "type": 1, "env_kwargs": {"robots": ["Panda"]}})
    with pytest.raises(DatasetError, match="only files mgtorch wrote"):
        measure_file(path)
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "'Stack'" in err
    (tmp_path / "notes.hdf5").write_text("not hdf5")
    assert main([str(tmp_path / "notes.hdf5")]) == 2
    assert "not an HDF5 file" in capsys.readouterr().err


@pytest.mark.parametrize("limit", ["speed", "table_force"])
def test_a_success_past_frankas_limits_is_not_kept(demo_file: Path, tmp_path: Path, limit: str,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """With joint-speed limits far below what the arm needs, every success goes past them: none is kept, each is
    counted as over the speed limit; with reject_over_limits=false the same attempts are kept, and their measured
    speed does exceed the lowered limits (so the rejection decided on the real measurement). The table-force limit
    set below zero rejects every success the same way (that a real press passes 100 N is tested above)."""
    import mgtorch.datagen.validity as validity
    import mgtorch.datagen.validity_record as validity_record

    if limit == "speed":
        monkeypatch.setattr(validity, "SPEED_LIMITS", tuple(0.05 * v for v in SPEED_LIMITS))  # what the probe reads
    else:  # what the record's limits_exceeded reads
        monkeypatch.setattr(validity_record, "TABLE_FORCE_LIMIT", -1.0)
    runs = {}
    threads = torch.get_num_threads()
    try:
        for reject in (True, False):
            runs[reject] = run_generation(GenerateConfig(
                task=TaskConfig("stack", "D0"), source=str(demo_file), num_demos=2, guarantee=False,
                out=str(tmp_path / f"run_{reject}"), progress=False, reject_over_limits=reject))
    finally:
        torch.set_num_threads(threads)
    kept, rejected = runs[False], runs[True]
    assert kept["num_success"] >= 1 and kept["num_over_limits"] == 0
    if limit == "speed":
        assert kept["physical_validity"]["speed_ratio_max"] > 1.0
    assert rejected["num_success"] == 0 and rejected["num_demos_in_file"] == 0 and rejected["success_rate"] == 0.0
    assert rejected["num_over_limits"] == kept["num_success"] == rejected["over_limits"][limit]
