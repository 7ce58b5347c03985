"""`python generate.py` end to end, as a user runs it (subprocesses from the repository root).

One uninterrupted run (8 Stack D0 demos, seed 0) is the reference: its files and stats are checked, every demo
is replayed from its initial state to success, and a 2-worker run and a killed-then-resumed run must write
exactly its demos. Error cases must stop with status 2 and one line on stderr (Hydra's own rejections of an
unknown task or key exit non-zero with its message).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgtorch.demos.record import SUCCESS_HOLD_STEPS
from mgtorch.envs.base import ManipulationEnv
from tests.sources import NUM_SOURCES

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
NUM_DEMOS = 8
STATS_KEYS = {"success_rate", "num_success", "num_failures", "num_problematic", "num_attempts",
              "ep_length_mean", "ep_length_std", "ep_length_max", "subtask_failures", "wall_time_s"}


def command(source: Path | str, out: Path, *overrides: str) -> list[str]:
    # hydra.run.dir keeps Hydra's own log folder out of the repository's data/
    return [sys.executable, "generate.py", f"source={source}", f"out={out}", "progress=false",
            f"hydra.run.dir={out.parent / (out.name + '.hydra')}", *overrides]


def generate(source: Path | str, out: Path, *overrides: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(command(source, out, *overrides), cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def check_ok(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, f"generate.py failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"


def read_demos(path: Path) -> list[dict]:
    """Per demo (in numeric order): attrs, actions, states, initial_state."""
    with h5py.File(path, "r") as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        return [{"name": n, "attrs": dict(f["data"][n].attrs), "actions": f["data"][n]["actions"][()],
                 "states": f["data"][n]["states"][()], "initial_state": f["data"][n]["initial_state"][()]}
                for n in names]


def assert_same_demos(a: list[dict], b: list[dict]) -> None:
    assert [d["attrs"]["attempt"] for d in a] == [d["attrs"]["attempt"] for d in b]
    for da, db in zip(a, b, strict=True):
        assert da["attrs"]["src_demo_index"] == db["attrs"]["src_demo_index"]
        np.testing.assert_array_equal(da["actions"], db["actions"], err_msg=da["name"])
        np.testing.assert_array_equal(da["states"], db["states"], err_msg=da["name"])


@pytest.fixture(scope="module")
def baseline(stack_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted 1-worker run of NUM_DEMOS Stack D0 demos with seed 0."""
    out = tmp_path_factory.mktemp("generate") / "baseline"
    check_ok(generate(stack_source, out, f"num_demos={NUM_DEMOS}", "seed=0"))
    return out


# ---------------------------------------------------------------------------------------------- outputs


def test_outputs_and_stats(baseline: Path, stack_source: Path) -> None:
    for name in ("demo.hdf5", "stats.json", "config.yaml"):
        assert (baseline / name).is_file(), f"{name} missing"
    assert not (baseline / "demo.hdf5.partial").exists()
    stats = json.loads((baseline / "stats.json").read_text())
    assert STATS_KEYS <= set(stats)
    assert stats["num_success"] == NUM_DEMOS
    assert stats["num_attempts"] == stats["num_success"] + stats["num_failures"] + stats["num_problematic"]
    assert stats["success_rate"] == pytest.approx(NUM_DEMOS / stats["num_attempts"])
    assert sum(stats["subtask_failures"].values()) == stats["num_failures"]
    assert stats["wall_time_s"] > 0
    lengths = [d["attrs"]["num_samples"] for d in read_demos(baseline / "demo.hdf5")]
    assert stats["ep_length_max"] == max(lengths)
    assert stats["ep_length_mean"] == pytest.approx(np.mean(lengths))
    assert stats["ep_length_std"] == pytest.approx(np.std(lengths))
    config = (baseline / "config.yaml").read_text()
    assert f"num_demos: {NUM_DEMOS}" in config and f"source: {stack_source}" in config


def test_demo_file_layout(baseline: Path) -> None:
    with h5py.File(baseline / "demo.hdf5", "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "stack" and env_args["env_kwargs"]["variant"] == "D0"
        names = list(data)
        assert len(names) == NUM_DEMOS
        total = 0
        for n in names:
            g = data[n]
            T = int(g.attrs["num_samples"])
            total += T
            assert g["actions"].shape == (T, 7) and g["states"].shape[0] == T
            assert g["rewards"].shape == (T,) and g["dones"].shape == (T,) and g["dones"][-1] == 1
            assert 0 <= int(g.attrs["src_demo_index"]) < NUM_SOURCES["stack"]
            assert "attempt" in g.attrs
            assert np.abs(g["actions"][()]).max() <= 1.0
            info = g["datagen_info"]
            for key in ("eef_pose", "target_pose", "gripper_action", "object_poses/cubeA", "object_poses/cubeB",
                        "subtask_term_signals/grasp"):
                assert key in info and info[key].shape[0] == T, key
            assert info["target_pose"].shape == (T, 4, 4)
            for key in ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"):
                assert g["obs"][key].shape[0] == T and g["next_obs"][key].shape[0] == T
        assert int(data.attrs["total"]) == total
        assert (data.attrs["adapt"], int(data.attrs["seed"])) == ("transform", 0)
        assert int(data.attrs["success_hold_steps"]) == SUCCESS_HOLD_STEPS  # the trainer reads it back


def test_every_demo_replays_to_success(baseline: Path) -> None:
    env = ManipulationEnv(task="stack", variant="D0")
    for demo in read_demos(baseline / "demo.hdf5"):
        env.set_state(demo["initial_state"])
        success = []
        for t, action in enumerate(demo["actions"]):
            np.testing.assert_array_equal(env.get_state(), demo["states"][t], err_msg=f"{demo['name']} step {t}")
            success.append(env.step(action)[2])
        assert any(success), f"{demo['name']} does not reach success on replay"
        assert success[-1], f"{demo['name']}: the demo should end at its success"


def test_two_workers_write_the_same_demos(baseline: Path, stack_source: Path, tmp_path: Path) -> None:
    out = tmp_path / "w2"
    check_ok(generate(stack_source, out, f"num_demos={NUM_DEMOS}", "seed=0", "workers=2"))
    assert_same_demos(read_demos(out / "demo.hdf5"), read_demos(baseline / "demo.hdf5"))
    s1, s2 = (json.loads((d / "stats.json").read_text()) for d in (baseline, out))
    for key in ("num_success", "num_failures", "num_problematic", "num_attempts", "subtask_failures"):
        assert s1[key] == s2[key], key


def test_resume_after_kill_matches_uninterrupted_run(baseline: Path, stack_source: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = command(stack_source, out, f"num_demos={NUM_DEMOS}", "seed=0")
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress = None
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                progress = json.loads((out / "progress.json").read_text())  # replaced atomically
            except FileNotFoundError:
                progress = None
            if progress and progress["num_success"] >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert progress is not None and 2 <= progress["num_success"] < NUM_DEMOS
    assert not (out / "demo.hdf5").exists() and (out / "demo.hdf5.partial").exists()

    check_ok(subprocess.run(cmd + ["resume=true"], cwd=REPO, capture_output=True, text=True, timeout=300))
    demos = read_demos(out / "demo.hdf5")
    attempts = [int(d["attrs"]["attempt"]) for d in demos]
    assert len(demos) == NUM_DEMOS
    assert all(a < b for a, b in zip(attempts, attempts[1:], strict=False)), attempts
    assert_same_demos(demos, read_demos(baseline / "demo.hdf5"))
    stats = json.loads((out / "stats.json").read_text())
    assert stats["num_success"] == NUM_DEMOS
    assert stats["num_attempts"] == json.loads((baseline / "stats.json").read_text())["num_attempts"]


def test_keep_failed_writes_failed_demos(stack_source: Path, tmp_path: Path) -> None:
    out = tmp_path / "failed"
    check_ok(generate(stack_source, out, "num_demos=4", "guarantee=false", "keep_failed=true", "adapt=replay"))
    stats = json.loads((out / "stats.json").read_text())
    assert stats["num_attempts"] == 4
    assert stats["num_failures"] > 0, "replaying untransformed sources should fail in new scenes"
    failed = read_demos(out / "demo_failed.hdf5")
    assert len(failed) == stats["num_failures"]
    assert all(d["attrs"]["failed_subtask"] in ("grasp", "place") for d in failed)
    ok = read_demos(out / "demo.hdf5") if stats["num_success"] else []
    assert len(ok) == stats["num_success"]
    attempts = sorted(int(d["attrs"]["attempt"]) for d in failed + ok)
    assert len(attempts) == 4 - stats["num_problematic"] and len(set(attempts)) == len(attempts)


# ----------------------------------------------------------------------------------------------- errors

ERROR_CASES = {  # name -> (overrides, expected status (None: any non-zero), text expected on stderr)
    "missing_source": (["source=/nonexistent.hdf5"], 2, "/nonexistent.hdf5 not found"),
    "not_a_dataset": (["source={bad}"], 2, "no 'data' group"),
    "unknown_variant": (["task.variant=D7"], 2, "no variant 'D7'"),
    "out_of_range": (["datagen.nn_k=0"], 2, "datagen.nn_k"),
    "existing_out": ([f"num_demos={NUM_DEMOS}", "seed=0"], 2, "resume=true"),  # out= the reference run
    "resume_other_hold": ([f"num_demos={NUM_DEMOS}", "seed=0", "resume=true", "datagen.success_hold_steps=3"], 2,
                          f"success_hold_steps={SUCCESS_HOLD_STEPS!r}, not 3"),  # out= the reference run too
    "unknown_task": (["task=nope"], None, "task/nope"),
    "unknown_key": (["nope=1"], None, "nope"),
}


@pytest.fixture(scope="module")
def error_runs(baseline: Path, stack_source: Path, tmp_path_factory: pytest.TempPathFactory
               ) -> dict[str, tuple[int, str]]:
    """Every error case, started at once (each pays the interpreter and Hydra start-up)."""
    root = tmp_path_factory.mktemp("errors")
    bad = root / "bad.hdf5"
    with h5py.File(bad, "w") as f:
        f.create_dataset("not_data", data=np.zeros(3))
    procs, results = {}, {}
    for name, (overrides, _, _) in ERROR_CASES.items():
        out = baseline if name in ("existing_out", "resume_other_hold") else root / name
        cmd = command(stack_source, out, *[o.format(bad=bad) for o in overrides])
        procs[name] = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if out == baseline:  # one at a time: together, one would find the folder claimed by the other
            _, err = procs[name].communicate(timeout=300)
            results[name] = (procs[name].returncode, err)
    for name, proc in procs.items():
        if name not in results:
            _, err = proc.communicate(timeout=300)
            results[name] = (proc.returncode, err)
    return results


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_error_exits_with_a_clear_message(case: str, error_runs: dict[str, tuple[int, str]]) -> None:
    _, status, text = ERROR_CASES[case]
    rc, err = error_runs[case]
    assert text in err, err
    if status is None:
        assert rc != 0
    else:
        assert rc == status, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err


def test_rejected_rerun_leaves_the_existing_run_intact(baseline: Path, error_runs: dict) -> None:
    assert error_runs["existing_out"][0] == 2 and error_runs["resume_other_hold"][0] == 2
    assert len(read_demos(baseline / "demo.hdf5")) == NUM_DEMOS
    assert json.loads((baseline / "stats.json").read_text())["num_success"] == NUM_DEMOS
    assert f"success_hold_steps: {SUCCESS_HOLD_STEPS}" in (baseline / "config.yaml").read_text()
    assert not (baseline / "demo.hdf5.partial").exists()


def test_report_tabulates_the_run(baseline: Path, tmp_path: Path) -> None:
    import csv

    import matplotlib.image

    proc = subprocess.run([sys.executable, "-m", "mgtorch.datagen.report", str(baseline), "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads((baseline / "stats.json").read_text())
    with (tmp_path / "generation_rates.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert (row["task"], row["adapt"], int(row["num_success"]), int(row["num_attempts"])) == (
        "stack", "transform", stats["num_success"], stats["num_attempts"])
    assert float(row["success_rate"]) == pytest.approx(stats["success_rate"])
    assert f"| {100 * stats['success_rate']:.1f} |" in (tmp_path / "generation_rates.md").read_text()
    assert matplotlib.image.imread(tmp_path / "generation_rates.png").ndim == 3
    missing = subprocess.run([sys.executable, "-m", "mgtorch.datagen.report", str(tmp_path / "none")], cwd=REPO,
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "no stats.json" in missing.stderr


def test_report_plot_pools_runs_of_the_same_setting() -> None:
    """Two runs of one (task, variant, perturb, adapt) and setting count as one bar: all successes over all
    attempts, with the binomial standard error of that pooled rate; other methods, groups and settings stay apart."""
    from mgtorch.datagen.report import pooled_rate

    def run(adapt: str, success: int, attempts: int, variant: str = "D0", setting: str = "") -> dict:
        return {"task": "stack", "variant": variant, "perturb": "none", "adapt": adapt, "num_success": success,
                "num_attempts": attempts, "setting": setting}

    rows = [run("transform", 40, 50), run("transform", 90, 100), run("replay", 5, 50), run("transform", 1, 4, "D1"),
            run("transform", 7, 10, setting="object_symmetry=False")]
    rate, err = pooled_rate(rows, ("stack", "D0", "none"), "transform")
    assert rate == pytest.approx(100 * 130 / 150)  # not the first run's 80% nor the mean of 80% and 90%
    assert err == pytest.approx(100 * (130 / 150 * 20 / 150 / 150) ** 0.5)
    assert pooled_rate(rows, ("stack", "D0", "none"), "replay") == pytest.approx((10.0, 100 * (0.1 * 0.9 / 50) ** 0.5))
    assert pooled_rate(rows, ("stack", "D0", "none"), "transform object_symmetry=False")[0] == pytest.approx(70.0)
    assert pooled_rate(rows, ("stack", "D1", "none"), "transform")[0] == pytest.approx(25.0)
    assert pooled_rate(rows, ("stack", "D1", "none"), "dmp") is None


def test_report_names_the_settings_that_differ(baseline: Path, tmp_path: Path) -> None:
    """Copies of a real run whose config.yaml differs in one datagen field, or lacks it (a run from before the
    field existed), get a setting naming just that field; the table keeps one row per run."""
    import shutil

    import yaml

    from mgtorch.datagen.report import collect

    config = yaml.safe_load((baseline / "config.yaml").read_text())
    for name, value in (("on", True), ("off", False), ("old", None)):
        run = tmp_path / name
        run.mkdir()
        shutil.copy(baseline / "stats.json", run / "stats.json")
        cfg = {**config, "datagen": {k: v for k, v in config["datagen"].items() if k != "object_symmetry"}}
        if value is not None:
            cfg["datagen"]["object_symmetry"] = value
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    settings = {Path(r["path"]).name: r["setting"] for r in collect([tmp_path])}
    assert settings == {"on": "object_symmetry=true", "off": "object_symmetry=false", "old": "object_symmetry=-"}
    assert [r["setting"] for r in collect([baseline])] == [""]  # a lone run names nothing


def test_workers_build_the_configured_adapter(stack_source: Path) -> None:
    """`adapt.frame` reaches the adapter the generation workers use (not only the config's validation)."""
    from mgtorch.datagen import runner
    from mgtorch.datagen.config import AdaptConfig, GenerateConfig

    for frame in ("object", "world"):
        runner._init_worker(GenerateConfig(adapt=AdaptConfig(name="dmp", frame=frame)), str(stack_source))
        assert runner._W["adapter"].frame == frame
