"""Recording episodes: per-step observations, actions, states and `datagen_info`, and source-demo collection.

`EpisodeRecorder` is shared by the source-demo recorder here and by data generation, so both write the same
robomimic layout. `record_source_demos` runs a task's scripted demonstrator until N successful demos are kept.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mgtorch.data.robomimic_io import DatasetWriter, Episode
from mgtorch.demos.scripted import demonstrator
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError, SimulationError

# steps a demo goes on after the task first succeeds: robosuite's human-demo collection goes on 10, so the data
# show the release (generation's default too: DatagenConfig.success_hold_steps)
SUCCESS_HOLD_STEPS = 10


class EpisodeRecorder:
    """Accumulates one episode. Call `before_step()` then `after_step(action, success)` every step.

    Per step it only keeps references to what the environment built (one dict of observations, the poses and
    signals datagen_info needs); the arrays are stacked once, in `episode`.
    """

    def __init__(self, env: ManipulationEnv) -> None:
        self.env = env
        self.initial_state = env.get_state()
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self._obs: list[dict[str, np.ndarray]] = []
        self._eef: list[np.ndarray] = []  # T_world_eef [4, 4] at the start of each step
        self._objects: list[list[np.ndarray]] = []  # T_world_obj [4, 4] per task object, in task.objects order
        self._signals: list[dict[str, bool]] = []
        self._targets: list[np.ndarray] = []  # the controller target each action produced [4, 4]

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def obs(self) -> dict[str, list[np.ndarray]]:
        """The observations so far, key -> one array per step."""
        return {k: [o[k] for o in self._obs] for k in (self._obs[0] if self._obs else ())}

    def before_step(self) -> None:
        env = self.env
        self.states.append(env.get_state())
        self._obs.append(env.observation())
        self._eef.append(env.eef_pose())
        self._objects.append([env.object_pose(name) for name in env.task.objects])
        self._signals.append(env.task.subtask_signals(env))

    def after_step(self, action: np.ndarray, success: bool) -> None:
        """Record the action just executed; the controller target it produced becomes `target_pose`."""
        self.actions.append(np.array(action, dtype=np.float64))
        self.rewards.append(float(success))
        self._targets.append(self.env.last_target.copy())

    def datagen_info(self) -> dict[str, np.ndarray]:
        """key -> [T, ...]: what `ManipulationEnv.datagen_info` gives at each step's start, and the target and
        gripper command of its action."""
        info = {"eef_pose": _stack(self._eef)}
        for j, name in enumerate(self.env.task.objects):
            info[f"object_poses/{name}"] = _stack([poses[j] for poses in self._objects])
        for name in self._signals[0]:
            info[f"subtask_term_signals/{name}"] = np.array([float(s[name]) for s in self._signals])
        info["target_pose"] = _stack(self._targets)
        info["gripper_action"] = np.array([[float(a[6])] for a in self.actions])
        return info

    def episode(self, attrs: dict | None = None) -> Episode:
        T = len(self.actions)
        dones = np.zeros(T, dtype=np.int64)
        dones[-1] = 1
        return Episode(
            actions=_stack(self.actions),
            states=_stack(self.states),
            obs={k: _stack([o[k] for o in self._obs]) for k in self._obs[0]},
            rewards=np.asarray(self.rewards),
            dones=dones,
            datagen_info=self.datagen_info(),
            attrs=dict(attrs or {}),
            initial_state=self.initial_state,
        )


def _stack(arrays: list[np.ndarray]) -> np.ndarray:
    """np.stack of same-shape arrays [T, ...]: the same array from np.array, which builds it in a third of the time
    (np.stack reshapes each of the T arrays in Python first)."""
    return np.array(arrays)


class SuccessHold:
    """Decides when a successful episode ends: once the task's predicate has held for `hold` consecutive steps
    after the step it first held on (robosuite's human-demo collection goes on 10 steps after the goal is
    reached); hold=0 ends it on the first success. A lapse restarts the count. `reached` is the latched success."""

    def __init__(self, hold: int) -> None:
        if hold < 0:
            raise ConfigError(f"success_hold_steps must be >= 0, got {hold}")
        self.hold = hold
        self.run = 0
        self.reached = False

    def update(self, success: bool) -> bool:
        """Account one step's success; True when the episode should end now."""
        self.reached = self.reached or success
        self.run = self.run + 1 if success else 0
        return self.run > self.hold


def run_actions(env: ManipulationEnv, actions: Iterable[np.ndarray], max_steps: int,
                stop_on_success: bool = True, success_hold_steps: int = 0,
                recorder: type[EpisodeRecorder] = EpisodeRecorder) -> tuple[EpisodeRecorder, bool]:
    """Execute actions while recording; returns the recorder and whether success was reached (latched).

    stop_on_success ends the episode `success_hold_steps` steps after the predicate first holds (see
    `SuccessHold`), or earlier when the actions run out. `recorder`: the recorder class (the two-arm one records
    both arms' datagen_info)."""
    rec = recorder(env)
    done = SuccessHold(success_hold_steps)
    for action in actions:
        if len(rec) >= max_steps:
            break
        rec.before_step()
        succ = env.act(action)
        rec.after_step(action, succ)
        if done.update(succ) and stop_on_success:
            break
    return rec, done.reached


@dataclass
class RecordStats:
    num_demos: int
    num_attempts: int
    num_problematic: int
    path: Path

    @property
    def success_rate(self) -> float:
        return self.num_demos / max(self.num_attempts, 1)


def record_source_demos(task: str, variant: str, num_demos: int, path: str | Path, seed: int = 0,
                        max_attempts: int | None = None, progress: bool = True,
                        success_hold_steps: int = SUCCESS_HOLD_STEPS, style: str = "clean") -> RecordStats:
    """Run the task's scripted demonstrator until `num_demos` successes; write them to `path` (robomimic HDF5).

    Each demo ends `success_hold_steps` steps after the task first succeeds (see `SuccessHold`; by default
    `DatagenConfig`'s, 10), or when the demonstrator's script ends; the value is stored in the file's
    `data` attributes.

    Attempt i resets the scene with seed `seed + i` and draws the demonstrator's variation from its own stream,
    so a file is reproducible from (task, variant, seed). Failed attempts are dropped and counted. `style` picks
    the demonstrator's style (`mgtorch.demos.scripted.demonstrator`), stored as the file's `style` attribute.
    """
    if num_demos < 1:
        raise ConfigError(f"num_demos must be >= 1, got {num_demos}")
    SuccessHold(success_hold_steps)  # validate before anything is written
    env = ManipulationEnv(task=task, variant=variant)  # an unknown task or variant is named before its script
    script = demonstrator(task, style)
    return record_episodes(env,
                           lambda env, rng: run_actions(env, _take(script(env, rng)), env.task.horizon,
                                                        success_hold_steps=success_hold_steps),
                           num_demos, path, seed, max_attempts, progress,
                           {"source": "scripted", "seed": seed, "success_hold_steps": success_hold_steps,
                            "style": style})


def record_episodes(env, run: Callable, num_demos: int, path: str | Path, seed: int, max_attempts: int | None,
                    progress: bool, attrs: dict) -> RecordStats:
    """The recording loop of `record_source_demos` (and of the two-arm recorder): attempt i resets `env` with
    seed `seed + i` and calls `run(env, rng)` -> (recorder, success) with rng = default_rng([seed, i, 1]); the
    successes go to `path` with the file attributes `attrs`, until `num_demos` of them (at most `max_attempts`
    attempts, default 5 per demo). An attempt the simulator fails on is dropped and counted."""
    max_attempts = max_attempts or 5 * num_demos
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    attempts = problematic = 0
    bar = tqdm(total=num_demos, desc=f"recording {env.task.name} {env.variant} source demos", disable=not progress)
    with DatasetWriter(path, env.env_args(), extra_attrs=attrs) as writer:
        while writer.num_demos < num_demos:
            if attempts >= max_attempts:
                raise ConfigError(f"only {writer.num_demos}/{num_demos} successful demos in {attempts} attempts; "
                                  f"raise max_attempts or check the task's demonstrator")
            env.reset(seed=seed + attempts)
            rng = np.random.default_rng([seed, attempts, 1])
            attempts += 1
            try:
                rec, ok = run(env, rng)
            except SimulationError:
                problematic += 1
                continue
            if ok:
                writer.append(rec.episode({"seed": seed + attempts - 1}))
                bar.update(1)
            bar.set_postfix(attempts=attempts)
    bar.close()
    return RecordStats(num_demos, attempts, problematic, path)


def _take(it: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
    yield from it
