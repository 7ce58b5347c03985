"""Run folders (mgtorch/runs.py) and the command line's failure paths, with real processes and real files.

One process per folder (a second run is refused and touches nothing), JSON outputs that stay standard JSON,
one sentence for an unusable `out=`, Ctrl-C with the resume hint and no traceback, MuJoCo's warnings kept out
of the working directory, and problematic attempts counted by reason.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.datagen.progress import AttemptOutcome, Progress, problem_reason
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError, SimulationError
from mgtorch.mujoco_log import MujocoWarning, route_mujoco_warnings
from mgtorch.runs import LOCK_NAME, claim_run_dir, write_json
from mgtorch.training.metrics import MetricLog

REPO = Path(__file__).resolve().parents[1]


def _no_constants(token: str) -> None:
    raise AssertionError(f"{token} is not standard JSON")


def strict_json(text: str) -> object:
    """``json.loads`` that refuses Python's NaN / Infinity extensions."""
    return json.loads(text, parse_constant=_no_constants)


def wait_for(predicate, proc: subprocess.Popen, what: str, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"the process ended ({proc.returncode}) before {what}:\n{proc.communicate()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


# --- JSON -------------------------------------------------------------------------------------------------------
def test_json_outputs_write_null_for_non_finite_values(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    write_json(path, {"loss": math.nan, "rates": [1.0, math.inf], "np": np.float32("nan"), "ok": 0.5,
                      "torch": torch.tensor(-math.inf), "nested": {"pair": (math.nan, 2)}})
    assert strict_json(path.read_text()) == {"loss": None, "rates": [1.0, None], "np": None, "ok": 0.5,
                                             "torch": None, "nested": {"pair": [None, 2]}}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # the temporary file was renamed into place

    log = MetricLog(tmp_path / "metrics.jsonl", resume=False)
    log.log({"step": 1, "loss": 0.25, "lr": 1e-3})
    log.log({"step": 2, "loss": math.nan, "valid_loss": math.inf, "lr": 1e-3})
    log.close()
    lines = [strict_json(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert lines == [{"step": 1, "loss": 0.25, "lr": 1e-3}, {"step": 2, "loss": None, "valid_loss": None, "lr": 1e-3}]


# --- claiming a folder ------------------------------------------------------------------------------------------
HOLD = textwrap.dedent("""
    import sys
    from pathlib import Path
    from mgtorch.runs import claim_run_dir
    with claim_run_dir(Path(sys.argv[1]), "generation"):
        print("held", flush=True)
        sys.stdin.read()  # until the test closes the pipe (or kills this process)
""")


def hold(out: Path) -> subprocess.Popen:
    """A process holding ``out`` until its stdin is closed."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_claimed_folder_is_refused_until_its_holder_exits(tmp_path: Path) -> None:
    out = tmp_path / "run"
    holder = hold(out)
    try:
        with pytest.raises(ConfigError, match=rf"^{out} is in use by another process \(pid {holder.pid}\) running a "
                                              r"generation there; wait for it to finish or choose another out=$"):
            with claim_run_dir(out, "generation"):
                pass
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    with claim_run_dir(out, "training"):  # released at exit
        assert (out / LOCK_NAME).read_text().strip() == str(os.getpid())

    killed = hold(out)
    killed.kill()  # the kernel drops the lock of a process that dies, so no stale lock blocks the next run
    killed.wait(timeout=30)
    with claim_run_dir(out, "training"):
        pass


def test_an_unusable_out_is_one_sentence(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(ConfigError, match=r"out=.*file is a file, not a folder; choose another out="):
        with claim_run_dir(tmp_path / "file", "training"):
            pass
    with pytest.raises(ConfigError, match=rf"^cannot create out={tmp_path}/file/run: {tmp_path}/file is a file, "
                                          r"not a folder"):
        with claim_run_dir(tmp_path / "file" / "run", "training"):
            pass


# --- generate.py and train.py as a user runs them -----------------------------------------------------------------
def generate_cmd(source: Path, out: Path, *overrides: str, hydra: Path | None = None) -> list[str]:
    # hydra.run.dir keeps Hydra's own log folder out of the repository's data/
    return [sys.executable, "generate.py", f"source={source}", f"out={out}", "progress=false",
            f"hydra.run.dir={hydra or out.parent / (out.name + '.hydra')}", *overrides]


def train_cmd(data: Path, out: Path, *overrides: str, hydra: Path | None = None) -> list[str]:
    return [sys.executable, "train.py", f"data.path={data}", f"out={out}", "progress=false", "wandb=disabled",
            "eval_episodes=0", "policy=bc", "++policy.overrides.hidden_dims=[32]",
            f"hydra.run.dir={hydra or out.parent / (out.name + '.hydra')}", *overrides]


def without_dac_override() -> list[str]:
    """A command prefix under which root obeys file permissions (root ignores a folder's mode otherwise)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: a read-only folder cannot be made read-only to the test")
    return ["setpriv", "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search"]


@pytest.fixture(scope="module")
def unusable_out_runs(stack_source: Path, demo_file: Path, tmp_path_factory: pytest.TempPathFactory
                      ) -> dict[str, tuple[int, str]]:
    """generate.py and train.py with out= an existing file and out= inside a read-only folder, started at once."""
    root = tmp_path_factory.mktemp("unusable")
    (root / "file").write_text("a regular file")
    readonly = root / "readonly"
    readonly.mkdir()
    prefix = without_dac_override()
    cases = {"generate_file": generate_cmd(stack_source, root / "file", "num_demos=1", hydra=root / "h1"),
             "generate_readonly": prefix + generate_cmd(stack_source, readonly / "run", "num_demos=1",
                                                        hydra=root / "h2"),
             "train_file": train_cmd(demo_file, root / "file", "steps=1", hydra=root / "h3"),
             "train_readonly": prefix + train_cmd(demo_file, readonly / "run", "steps=1", hydra=root / "h4")}
    readonly.chmod(0o555)
    procs = {name: subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name, cmd in cases.items()}
    try:
        return {name: (proc.wait(timeout=300), proc.communicate()[1]) for name, proc in procs.items()}
    finally:
        readonly.chmod(0o755)


@pytest.mark.slow
@pytest.mark.parametrize("case,text", [
    ("generate_file", r"out=\S+/file is a file, not a folder; choose another out= for the generation run"),
    ("train_file", r"out=\S+/file is a file, not a folder; choose another out= for the training run"),
    ("generate_readonly", r"cannot write to out=\S+/readonly/run \(Permission denied\); choose a folder you can"),
    ("train_readonly", r"cannot write to out=\S+/readonly/run \(Permission denied\); choose a folder you can"),
])
def test_unusable_out_exits_with_one_sentence(case: str, text: str, unusable_out_runs: dict) -> None:
    rc, err = unusable_out_runs[case]
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(text, lines[0]), lines[0]


@pytest.mark.slow
def test_runs_needing_the_same_missing_source_record_it_once(tmp_path: Path) -> None:
    """Two generations started together, each into its own out=, both needing the default source file that does
    not exist yet: one records it while the other waits, then both generate from it (written together, the file
    was corrupt and both runs failed)."""
    cmds = [[sys.executable, str(REPO / "generate.py"), f"out={name}", "num_source_demos=2", "num_demos=1",
             "progress=false", "physical_validity=false", f"hydra.run.dir={name}.hydra"] for name in ("a", "b")]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(REPO)}) for cmd in cmds]
    outs = [proc.communicate(timeout=600) for proc in procs]
    for proc, (_, stderr) in zip(procs, outs, strict=True):
        assert proc.returncode == 0, stderr
    stdout = "".join(o for o, _ in outs)
    assert stdout.count("recording 2 with the scripted demonstrator") == 1, stdout
    sources = list((tmp_path / "data" / "source").glob("*.hdf5"))
    assert len(sources) == 1
    with h5py.File(sources[0], "r") as f:
        assert sorted(f["data"]) == ["demo_0", "demo_1"]
    for name in ("a", "b"):
        assert json.loads((tmp_path / name / "stats.json").read_text())["source"] == str(sources[0].relative_to(
            tmp_path))


@pytest.mark.slow
def test_a_second_generation_into_a_running_ones_folder_is_refused(stack_source: Path, tmp_path: Path) -> None:
    """The first run is left alone by the second; Ctrl-C then stops it with the resume hint and no traceback, and
    the hint is right: resuming completes the file."""
    out = tmp_path / "gen"
    first = subprocess.Popen(generate_cmd(stack_source, out, "num_demos=200"), cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / "progress.json").exists(), first, "the first run saved progress")
        second = subprocess.run(generate_cmd(stack_source, out, "num_demos=200"), cwd=REPO, capture_output=True,
                                text=True, timeout=300)
        assert first.poll() is None, "the first run ended before the second was refused; the test proves nothing"
        assert second.returncode == 2, second.stderr
        assert second.stderr.strip() == (f"error: {out} is in use by another process (pid {first.pid}) running a "
                                         f"generation there; wait for it to finish or choose another out=")
        done = json.loads((out / "progress.json").read_text())["num_success"]
        wait_for(lambda: json.loads((out / "progress.json").read_text())["num_success"] > done, first,
                 "the first run stored another demo after the refusal")
        first.send_signal(signal.SIGINT)
        stdout, stderr = first.communicate(timeout=120)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.count("resume=true") == 1 and "[mgtorch] interrupted after" in stderr, stderr
    progress = json.loads((out / "progress.json").read_text())
    with h5py.File(out / "demo.hdf5.partial", "r") as f:  # every demo the first run counted is intact
        assert len(f["data"]) >= progress["num_success"] > done
        assert all(f[f"data/{n}/actions"].shape[0] == f[f"data/{n}"].attrs["num_samples"] for n in f["data"])
    resumed = subprocess.run(generate_cmd(stack_source, out, f"num_demos={progress['num_success'] + 1}",
                                          "resume=true"), cwd=REPO, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    with h5py.File(out / "demo.hdf5", "r") as f:
        assert len(f["data"]) == progress["num_success"] + 1


@pytest.mark.slow
def test_a_second_training_into_a_running_ones_folder_is_refused(demo_file: Path, tmp_path: Path) -> None:
    from mgtorch.training.trainer import PolicySelect, TrainConfig, train

    out = tmp_path / "train"
    first = subprocess.Popen(train_cmd(demo_file, out, "steps=1000000", "ckpt_every=20", "log_every=10"),
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / "last.pt").exists(), first, "the first run wrote a checkpoint")
        second = TrainConfig(policy=PolicySelect("bc", {"hidden_dims": [32]}), out=str(out), steps=5, wandb="disabled",
                             eval_episodes=0, progress=False, resume=True)
        second.data.path = str(demo_file)
        with pytest.raises(ConfigError, match=rf"in use by another process \(pid {first.pid}\) running a training"):
            train(second)
        assert first.poll() is None, "the first run ended before the second was refused; the test proves nothing"
        first.send_signal(signal.SIGINT)
        _, stderr = first.communicate(timeout=120)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 130, stderr
    assert "Traceback" not in stderr and stderr.count("resume=true") == 1, stderr
    assert f"{out / 'last.pt'} holds step " in stderr, stderr
    steps = [strict_json(line)["step"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(10, 10 * len(steps) + 1, 10))  # one writer: every record once, in order


# --- MuJoCo's log -----------------------------------------------------------------------------------------------
UNSTABLE = textwrap.dedent("""
    import json, sys, warnings
    from pathlib import Path
    import mujoco
    import numpy as np
    from mgtorch.envs.base import ManipulationEnv
    from mgtorch.errors import SimulationError
    from mgtorch.mujoco_log import MujocoWarning, mujoco_warnings_to, route_mujoco_warnings

    def unstable_step():  # a huge joint velocity: MuJoCo warns of bad accelerations and the env raises
        env = ManipulationEnv(task="stack", variant="D0")
        env.reset(seed=0)
        env.data.qvel[:] = 1e5
        try:
            env.act(np.zeros(7))
        except SimulationError as error:
            return str(error)

    mode, result = sys.argv[1], {}
    if mode in ("python", "env_alone"):  # routed by hand, or by the environment itself
        if mode == "python":
            route_mujoco_warnings(None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result["error"] = unstable_step()
        result["warnings"] = [str(w.message) for w in caught if w.category is MujocoWarning]
    elif mode == "run_log":
        with mujoco_warnings_to(Path("run") / "mujoco_warnings.log"):
            result["error"] = unstable_step()
    else:  # MuJoCo's default handler and no mgtorch environment: the provocation does write the file
        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='.1'/></body>"
                                           "</worldbody></mujoco>")
        d = mujoco.MjData(m)
        d.qvel[:] = 1e5
        d.qacc_warmstart[:] = np.nan
        d.qfrc_applied[:] = np.inf
        mujoco.mj_step(m, d)
        result["error"] = "MuJoCo reported bad accelerations at step 0"
    print(json.dumps(result))
""")


@pytest.mark.parametrize("mode", ["default", "python", "env_alone", "run_log"])
def test_mujoco_warnings_stay_out_of_the_working_directory(mode: str, tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    proc = subprocess.run([sys.executable, "-c", UNSTABLE, mode], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stderr
    result = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("{")))
    assert result["error"] == "MuJoCo reported bad accelerations at step 0"  # the env still detects it
    log = tmp_path / "MUJOCO_LOG.TXT"
    if mode == "default":  # without any mgtorch environment MuJoCo writes its log where it runs
        assert "Nan, Inf or huge value in QACC" in log.read_text()
        return
    assert not log.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    if mode in ("python", "env_alone"):
        assert result["warnings"] and all(w.startswith("MuJoCo: Nan, Inf or huge value in QACC") and "Time" not in w
                                          for w in result["warnings"])
    else:
        assert "Nan, Inf or huge value in QACC" in (tmp_path / "run" / "mujoco_warnings.log").read_text()


def test_a_state_mujoco_reset_mid_step_is_problematic() -> None:
    """On a velocity past its limit MuJoCo resets the state to the model's start inside mj_step and carries on;
    the step ends looking calm, at the start pose, and only the warning counter tells."""
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    env.data.qvel[0] = 1e11  # above mjMAXVAL (1e10)
    with pytest.raises(SimulationError, match="reset the simulation after a bad position or velocity"), \
            pytest.warns(MujocoWarning, match="QVEL"):
        env.act(np.zeros(7))
    assert np.abs(env.data.qvel).max() < 1e3  # what the velocity check alone would have seen


# --- problematic attempts ---------------------------------------------------------------------------------------
def test_problematic_attempts_are_counted_by_reason_and_survive_resume(tmp_path: Path) -> None:
    env = ManipulationEnv(task="stack", variant="D0")
    errors = []
    route_mujoco_warnings(None)  # as the entry points do: MuJoCo's text as Python warnings, not MUJOCO_LOG.TXT here
    for steps in (0, 3):  # the same failure at two different steps
        env.reset(seed=1)
        for _ in range(steps):
            env.act(np.zeros(7))
        env.data.qvel[:] = 1e5
        with pytest.raises(SimulationError) as caught, pytest.warns(MujocoWarning, match="huge value in QACC"):
            env.act(np.zeros(7))
        errors.append(str(caught.value))
    assert errors[0] != errors[1]
    prog = Progress()
    for a, error in enumerate(errors + ["simulation diverged at step 17 (non-finite or huge velocity)"]):
        prog.count(AttemptOutcome(a, False, True, None, [0], None, 5, error, None))
    prog.count(AttemptOutcome(3, False, False, "grasp", [0], None, 9, "", None))
    assert prog.problematic_reasons == {"MuJoCo reported bad accelerations": 2,
                                        "simulation diverged (non-finite or huge velocity)": 1}
    assert (prog.num_problematic, prog.num_failures, prog.subtask_failures) == (3, 1, {"grasp": 1})
    write_json(tmp_path / "progress.json", prog.record(), indent=None)  # as the runner saves it; resume reads it
    assert Progress.from_record(json.loads((tmp_path / "progress.json").read_text())) == prog
    assert problem_reason("Nan in QACC at DOF 12, value 3.5e+07 after 0.25 s") == "Nan in QACC, value # after # s"


def test_progress_keeps_demo_lengths_as_exact_sums(tmp_path: Path) -> None:
    """The lengths' mean, std and max from progress.json's integer sums equal numpy's over the lengths themselves,
    the file does not grow with the number of demos, and a progress.json listing every length (as earlier
    versions wrote it) resumes to the same counters."""
    rng = np.random.default_rng(0)
    lengths = rng.integers(60, 400, 5000)
    prog = Progress()
    sizes = []
    for a, n in enumerate(lengths):
        prog.count(AttemptOutcome(a, True, False, None, [0], None, int(n), "", None))
        if a in (9, 4999):
            write_json(tmp_path / "progress.json", prog.record(), indent=None)
            sizes.append((tmp_path / "progress.json").stat().st_size)
    mean, std, top = prog.length_stats()
    assert mean == pytest.approx(lengths.mean(), rel=1e-15)
    assert std == pytest.approx(lengths.std(), rel=1e-12)
    assert top == lengths.max() and prog.control_steps == lengths.sum()
    assert sizes[1] - sizes[0] < 40  # a few more digits in the sums, not 4990 more entries
    assert Progress.from_record(json.loads((tmp_path / "progress.json").read_text())) == prog
    old = {k: v for k, v in prog.record().items() if not k.startswith("length_")} | {"lengths": lengths.tolist()}
    assert Progress.from_record(old) == prog
    assert Progress().length_stats() == (0.0, 0.0, 0)
