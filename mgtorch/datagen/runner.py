"""The generation job: many attempts (optionally in worker processes), stored, counted, resumable.

Determinism: attempt a always uses the scene seed and random stream derived from (seed, a), and results are
consumed in attempt order, so `workers=N` writes exactly what one process writes for the same seed.
Resume: every consumed attempt updates `progress.json` (atomic rename) after the demo files are flushed;
`resume=true` continues from there, so a killed run neither loses nor duplicates a demo.
One run per folder: the run claims `out` (mgtorch/runs.py) before it opens anything there for writing, so a second
run started into the same folder is refused and the first one's files are left alone.
Physical validity (`physical_validity=true`): every attempt is measured at every physics step while it runs (a
`ValidityProbe` on the worker's environment, mgtorch/datagen/validity.py) and the numbers of the kept ones are
counted; progress.json holds the sums and maxima of the demos counted so far, and a resumed run measures from the
file (re-simulating) any kept demo they do not cover. With `reject_over_limits=true` (the default) a success whose
arm (either arm of a two-arm task) went past Franka's speed, torque or range limits at any physics step, or pressed
into the table with more than 100 N, is not kept (Franka's reflexes would have stopped the real arm): kept demos
hold within the limits, and stats.json counts the rejected ones by limit (two arms: by arm and limit).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from multiprocessing import forkserver
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mgtorch.adapt.registry import adapter_from_config
from mgtorch.data.robomimic_io import DatasetWriter, list_demos, read_episode
from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.generator import AttemptResult, generate_attempt
from mgtorch.datagen.progress import AttemptOutcome, Progress
from mgtorch.datagen.ray_launcher import RayPool
from mgtorch.datagen.selection import get_selection
from mgtorch.datagen.source import SourceDemo, load_source_demos
from mgtorch.datagen.task_kind import task_kind
from mgtorch.datagen.validity import measure_demo
from mgtorch.datagen.validity_rollout import make_probe
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError, DatasetError
from mgtorch.mujoco_log import LOG_NAME, mujoco_warnings_to, route_mujoco_warnings
from mgtorch.render.cameras import CameraRenderer, image_size
from mgtorch.runs import (
    RunInterrupted,
    check_run_dir,
    claim_run_dir,
    generated_dir,
    recording_lock,
    write_json,
    write_text,
)


def resolve_paths(cfg: GenerateConfig) -> tuple[Path, Path]:
    """(source file, output folder) of a run: the configured ones, else the defaults (mgtorch/runs.py)."""
    hold = cfg.datagen.success_hold_steps
    style = "" if cfg.source_style == "clean" else f"_{cfg.source_style}"
    source = Path(cfg.source or f"data/source/{cfg.task.name}_D0{f'_hold{hold}' if hold else ''}{style}.hdf5")
    out = Path(cfg.out) if cfg.out else generated_dir(cfg.task.name, cfg.task.variant, cfg.adapt.name,
                                                      cfg.task.perturb)
    return source, out


def attempt_seed(seed: int, attempt: int) -> int:
    return int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0])


def run_attempt(env: ManipulationEnv, sources: list, adapter, datagen, seed: int, a: int, probe=None,
                generate: Callable[..., AttemptResult] = generate_attempt) -> AttemptResult:
    """Attempt `a` of a run with `seed`: its scene (`attempt_seed`) and its own random stream, so any run of
    attempt `a` does the same, with `probe` (reset first) attached as `env.monitor` while it runs. `generate`:
    the task kind's attempt function (`generate_attempt` for a single arm)."""
    env.reset(seed=attempt_seed(seed, a))
    rng = np.random.default_rng([seed, a, 7])
    if probe is not None:  # measured while it runs, rather than simulated again once kept
        probe.reset()
        env.monitor = probe
    try:
        return generate(env, sources, adapter, datagen, rng, record=True)
    finally:
        env.monitor = None


def make_env(cfg: GenerateConfig, cameras: bool = True) -> ManipulationEnv:
    """The run's environment; cameras=False: without its cameras (a low-dim observation)."""
    return task_kind(cfg.task.name).env_class(task=cfg.task.name, variant=cfg.task.variant, perturb=cfg.task.perturb,
                                              cameras=tuple(cfg.cameras) if cameras else (),
                                              camera_size=cfg.camera_size)


# --- worker side ------------------------------------------------------------------------------------------------
_W: dict = {}


def _init_worker(cfg: GenerateConfig, source: str | list[SourceDemo], mujoco_log: str | None = None,
                 pool: bool = False) -> None:
    torch.set_num_threads(1)  # attempts are parallel across processes; tiny tensor ops lose to thread hand-offs
    if pool:  # Ctrl-C reaches the whole process group: the main process stops the pool, workers just end
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        route_mujoco_warnings(Path(mujoco_log) if mujoco_log else None)
    # camera_render=attempt: the env renders every step's observation; kept: a low-dim env, and the stored demos'
    # frames are rendered afterwards from their recorded states
    env = make_env(cfg, cameras=cfg.camera_render == "attempt")
    renderer = CameraRenderer(env.model, cfg.cameras, *image_size(cfg.camera_size), scene=env.task.name) \
        if cfg.cameras and cfg.camera_render == "kept" else None
    kind = task_kind(cfg.task.name)
    sources = _load_sources(cfg, source, env.task) if isinstance(source, str) else source  # Ray: demos given
    _W.update(cfg=cfg, env=env, sources=sources, adapter=adapter_from_config(cfg.adapt),
              probe=make_probe(env) if cfg.physical_validity else None, renderer=renderer,
              generate=kind.generate_attempt)


def _load_sources(cfg: GenerateConfig, source: str | Path, task) -> list:
    """The run's source demos: a single-arm task's segmented as `datagen.segmentation` says, a two-arm task's by
    its own loader (its termination signals)."""
    kind = task_kind(cfg.task.name)
    if kind.name == "single-arm":
        return load_source_demos(source, task, cfg.datagen.segmentation, cfg.datagen.boundaries_file)
    if cfg.datagen.segmentation != "signals":
        raise ConfigError(f"datagen.segmentation={cfg.datagen.segmentation} is for single-arm tasks; two-arm "
                          f"task {cfg.task.name!r} segments its sources by their termination signals")
    return kind.load_sources(source, task)


def _run_attempt(a: int) -> AttemptOutcome:
    cfg, env, probe = _W["cfg"], _W["env"], _W["probe"]
    r = run_attempt(env, _W["sources"], _W["adapter"], cfg.datagen, cfg.seed, a, probe, _W["generate"])
    validity = probe.result() if probe is not None and r.success else None
    over_limits = tuple(validity.limits_exceeded()) if validity is not None and cfg.reject_over_limits else ()
    success = r.success and not over_limits
    failed_subtask = "over_limits" if over_limits else r.failed_subtask
    ep = None
    if (success or cfg.keep_failed) and r.recorder is not None and len(r.recorder) > 0:
        ep = r.recorder.episode({"src_demo_index": int(r.src_demo_indices[0]),
                                 "src_demo_indices": np.asarray(r.src_demo_indices, dtype=np.int64),
                                 "attempt": a, "failed_subtask": failed_subtask or "",
                                 "perturb_dir": env.perturb_dir.copy()})
        if _W["renderer"] is not None:  # after the attempt: the next one starts from its own reset
            ep.obs.update(_W["renderer"].render_states(env, ep.states))
    if not success or ep is None:
        validity = None
    return AttemptOutcome(a, success, r.problematic, failed_subtask, r.src_demo_indices, ep, r.num_steps,
                          r.error, validity, over_limits, r.abort_reason)


# --- main side --------------------------------------------------------------------------------------------------
def start_forkserver() -> mp.context.BaseContext:
    """The forkserver context, its server started now (it returns at once; the server imports torch, mujoco and
    this module in the background, about a second, so that every worker forks with them already loaded).
    forkserver, not fork: the caller may already have started torch's OpenMP threads, which a fork would break."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["mgtorch.datagen.runner"])
    forkserver.ensure_running()
    return ctx


def run_generation(cfg: GenerateConfig, config_yaml: str | None = None) -> dict:
    """Generate demos as configured; returns the stats dict also written to `<out>/stats.json`.

    config_yaml: the resolved config to store as `<out>/config.yaml` once the run is known to be valid.
    Raises ConfigError when `out` is held by another run (or is not a folder that can be written); Ctrl-C raises
    RunInterrupted saying what was kept and how to resume.
    """
    if cfg.workers > 1 and cfg.launcher == "local":
        start_forkserver()  # its torch import overlaps the checks and file set-up below
    route_mujoco_warnings(None)  # not MUJOCO_LOG.TXT in the working directory (while recording sources, say)
    kind = task_kind(cfg.task.name)
    task = kind.get_task(cfg.task.name, cfg.task.variant)
    adapter_from_config(cfg.adapt)  # fail early on an unknown method or strategy, before anything is written
    if not cfg.source:
        kind.check_demonstrator(cfg.task.name, cfg.source_style)  # and on a style the task's demonstrator lacks
    get_selection(cfg.datagen.selection)
    if cfg.datagen.subtask_term_offset_range is not None and \
            len(cfg.datagen.subtask_term_offset_range) != len(task.subtasks):
        raise ConfigError(f"datagen.subtask_term_offset_range has {len(cfg.datagen.subtask_term_offset_range)} "
                          f"entries; task {task.name!r} has {len(task.subtasks)} subtasks")
    source, out = resolve_paths(cfg)
    check_run_dir(out, "generation")  # an unusable out= fails now, not after recording source demos
    if not source.exists():
        if cfg.source:
            raise DatasetError(f"source file {source} not found; give an existing robomimic HDF5 with "
                               f"datagen_info (source=...) or leave source empty to record demos")
        with recording_lock(source):  # runs started together record the missing source once, one after another
            if not source.exists():
                print(f"[mgtorch] no source demos at {source}: recording {cfg.num_source_demos} with the scripted "
                      f"demonstrator")
                st = kind.record_sources(cfg.task.name, "D0", cfg.num_source_demos, source, seed=cfg.seed,
                                         progress=cfg.progress, success_hold_steps=cfg.datagen.success_hold_steps,
                                         style=cfg.source_style)
                print(f"[mgtorch] recorded {st.num_demos} source demos in {st.num_attempts} attempts -> {source}")
    _load_sources(cfg, source, task)  # fail early on a malformed source file, before any output exists
    env = make_env(cfg)  # unknown cameras, a bad camera_size or no offscreen GL fail here, before any output
    env_args = env.env_args()
    env.close()
    with claim_run_dir(out, "generation"), mujoco_warnings_to(out / LOG_NAME):
        return _generate(cfg, source, out, config_yaml, env_args)


def _generate(cfg: GenerateConfig, source: Path, out: Path, config_yaml: str | None, env_args: dict) -> dict:
    """run_generation's work once `out` is this process's."""
    demo_path, failed_path, progress_path = out / "demo.hdf5", out / "demo_failed.hdf5", out / "progress.json"
    if (demo_path.exists() or progress_path.exists()) and not cfg.resume:
        raise ConfigError(f"{out} already holds a generation run; pass resume=true to continue it or choose "
                          f"another out=")
    prog = Progress.from_record(json.loads(progress_path.read_text())) if cfg.resume and progress_path.exists() \
        else Progress()
    extra = {"generator": "mgtorch", "adapt": cfg.adapt.name, "source": str(source), "seed": cfg.seed,
             "success_hold_steps": cfg.datagen.success_hold_steps}
    # a resumed file written with other settings is refused here, before config.yaml is replaced
    writer = DatasetWriter(demo_path, env_args, extra, resume=cfg.resume, images=cfg.image_storage)
    failed_writer = DatasetWriter(failed_path, env_args, extra, resume=cfg.resume, images=cfg.image_storage) \
        if cfg.keep_failed else None
    if config_yaml is not None:
        write_text(out / "config.yaml", config_yaml)
    _reconcile(prog, writer)
    if cfg.physical_validity:
        _measure_uncounted(prog, writer, cfg)
    # failed demos already stored by a killed run (appended, progress not yet saved) are not stored twice
    failed_seen = _max_attempt(failed_writer) if failed_writer is not None else -1
    max_attempts = cfg.max_attempts or (20 * cfg.num_demos if cfg.guarantee else cfg.num_demos)
    target = cfg.num_demos if cfg.guarantee else min(cfg.num_demos, max_attempts)

    def finished() -> bool:
        return (prog.num_success >= target if cfg.guarantee else prog.next_attempt >= target) \
            or prog.next_attempt >= max_attempts

    bar = tqdm(total=target, initial=prog.num_success if cfg.guarantee else prog.next_attempt,
               desc=f"generating {cfg.task.name} {cfg.task.variant} ({cfg.adapt.name})", disable=not cfg.progress,
               unit="demo" if cfg.guarantee else "attempt")
    t0 = time.perf_counter() - prog.wall_time
    pool, pool_start_s = None, 0.0
    try:
        if cfg.launcher == "ray":  # actors in place of the pool's processes (mgtorch/datagen/ray_launcher.py)
            t_pool = time.perf_counter()
            task = task_kind(cfg.task.name).get_task(cfg.task.name, cfg.task.variant)
            pool = RayPool(cfg, _load_sources(cfg, source, task))
            pool_start_s = time.perf_counter() - t_pool
        elif cfg.workers > 1:
            t_pool = time.perf_counter()
            pool = start_forkserver().Pool(cfg.workers, _init_worker, (cfg, str(source), str(out / LOG_NAME), True))
            pool_start_s = time.perf_counter() - t_pool  # waits for the rest of the forkserver's torch import
        else:
            _init_worker(cfg, str(source))
        results = _attempts(pool, prog.next_attempt, max_attempts, cfg.workers) if not finished() else iter(())
        for r in results:
            if r.success:
                writer.append(r.episode)
            elif not r.problematic and failed_writer is not None and r.episode is not None and r.attempt > failed_seen:
                failed_writer.append(r.episode)
            prog.count(r)
            prog.wall_time = time.perf_counter() - t0
            if failed_writer is not None:
                failed_writer.flush()
            write_json(progress_path, prog.record(), indent=None)  # once per attempt: compact
            bar.n = prog.num_success if cfg.guarantee else prog.next_attempt
            rate = prog.num_success / max(prog.wall_time, 1e-9) * 60
            bar.set_postfix(success=prog.num_success, attempts=prog.next_attempt,
                            rate=f"{prog.num_success / max(prog.next_attempt, 1):.0%}", per_min=f"{rate:.0f}")
            if finished():  # checked before the next result is waited for
                break
        if pool:
            pool.terminate()  # every result needed is consumed; attempts still in flight are dropped
    except BaseException as error:
        if pool:
            pool.terminate()
        bar.close()
        kept = (f"interrupted after {prog.next_attempt} attempts; {prog.num_success} demos kept in "
                f"{writer.partial_path}. Continue with the same command plus resume=true")
        if isinstance(error, KeyboardInterrupt):
            raise RunInterrupted(kept) from None  # the command line prints it, without a traceback
        print(f"\n[mgtorch] {kept}", file=sys.stderr)
        raise
    finally:
        if pool:
            pool.join()
    bar.close()
    writer.close()
    if failed_writer is not None:
        failed_writer.close()
    stats = {**_stats(prog, cfg, source, out), "pool_start_s": pool_start_s, "launcher": cfg.launcher}
    write_json(out / "stats.json", stats)
    return stats


def _attempts(pool, start: int, stop: int, workers: int):
    """Results of attempts start, start+1, ... in order. With a pool, a window of 16 attempts per worker stays in
    flight, so no worker idles at a batch boundary; attempts still running when the caller stops are dropped."""
    if pool is None:
        yield from map(_run_attempt, range(start, stop))
        return
    if isinstance(pool, RayPool):
        yield from pool.imap_ordered(start, stop)
        return
    pending: deque = deque()
    nxt = start
    while pending or nxt < stop:
        while nxt < stop and len(pending) < 16 * workers:
            pending.append(pool.apply_async(_run_attempt, (nxt,)))
            nxt += 1
        yield pending.popleft().get()


def _reconcile(prog: Progress, writer: DatasetWriter) -> None:
    """A kill between appending a demo and saving progress leaves a demo the progress file does not know."""
    if writer.num_demos == prog.num_success:
        return
    if writer.num_demos < prog.num_success:
        raise DatasetError(f"{writer.partial_path} holds {writer.num_demos} demos but progress.json counts "
                           f"{prog.num_success}; the run directory is inconsistent: start a new out=")
    import h5py

    with h5py.File(writer.partial_path, "r") as f:
        last = max(int(f[f"data/{n}"].attrs["attempt"]) for n in writer.demo_names)
        lengths = [int(f[f"data/{n}"].attrs["num_samples"]) for n in writer.demo_names[prog.num_success:]]
    for n in lengths:
        prog.add_length(n)
    prog.control_steps += sum(lengths)
    prog.num_success = writer.num_demos
    prog.next_attempt = max(prog.next_attempt, last + 1)


def _measure_uncounted(prog: Progress, writer: DatasetWriter, cfg: GenerateConfig) -> None:
    """Measure the kept demos progress.json's physical validity does not cover yet: those a killed run stored
    after its last progress save, or all of a run begun with physical_validity=false (or before it existed)."""
    names = writer.demo_names[prog.physical_validity.num_demos:]
    if not names:
        return
    writer.flush()
    env = make_env(cfg, cameras=False)
    for name in names:
        ep = read_episode(writer.partial_path, name)
        prog.physical_validity.merge(measure_demo(env, ep.start_state, ep.actions, ep.states,
                                                  ep.attrs.get("perturb_dir"), f"{writer.partial_path}:{name}"))


def _max_attempt(writer: DatasetWriter) -> int:
    import h5py

    if writer.num_demos == 0:
        return -1
    writer.flush()
    with h5py.File(writer.partial_path, "r") as f:
        return max(int(f[f"data/{n}"].attrs["attempt"]) for n in writer.demo_names)


def _stats(prog: Progress, cfg: GenerateConfig, source: Path, out: Path) -> dict:
    length_mean, length_std, length_max = prog.length_stats()
    n = prog.next_attempt
    return {
        "task": cfg.task.name, "variant": cfg.task.variant, "adapt": cfg.adapt.name,
        "perturb": cfg.task.perturb, "selection": cfg.datagen.selection,
        "success_rate": prog.num_success / max(n, 1),
        "num_success": prog.num_success, "num_failures": prog.num_failures,
        "num_problematic": prog.num_problematic, "num_attempts": n,
        "ep_length_mean": length_mean, "ep_length_std": length_std, "ep_length_max": length_max,
        "num_control_steps": prog.control_steps,  # all attempts' (a resumed run: since progress.json had it)
        "subtask_failures": prog.subtask_failures,
        "problematic_reasons": prog.problematic_reasons,  # the simulator's errors, step numbers and values removed
        # successes not kept because the arm went past Franka's limits (reject_over_limits), and which limits
        "num_over_limits": prog.num_over_limits, "over_limits": prog.over_limits,
        # failures ended before a segment executed, by reason: datagen.feasibility (out_of_reach, ik_joint_limits)
        # and transit=plan|optimize (plan_not_found, plan_goal_in_collision, optimize_collides, transit_goal_ik)
        "aborted": prog.aborted, "transit": cfg.datagen.transit,
        "wall_time_s": prog.wall_time,
        "demos_per_min": prog.num_success / max(prog.wall_time, 1e-9) * 60,
        "workers": cfg.workers, "seed": cfg.seed,
        "source": str(source), "demo_file": str(out / "demo.hdf5"),
        "num_demos_in_file": len(list_demos(out / "demo.hdf5")) if (out / "demo.hdf5").exists() else 0,
        # over the kept demos, every physics step (mgtorch/datagen/validity.py); null with physical_validity=false
        "physical_validity": prog.physical_validity.report() if cfg.physical_validity else None,
    }
