"""Turn demos recorded without datagen_info (teleoperation, another recorder) into a source file for generation.

    python -m mgtorch.datagen.prepare_source SRC.hdf5 OUT.hdf5 --task stack [--variant D0] [--overwrite]

As MimicGen's prepare_src_dataset.py does for robosuite, every recorded state is restored in the task's
environment and the datagen_info generation reads is taken from it, step by step:

    eef_pose                 T_world_eef measured in the restored state
    target_pose              the controller target of the step's action, by the delta convention
                             (`OSCController.delta_to_target`: p* = p + a[:3] max_dpos, R* = exp(a[3:6] max_drot) R
                             from the measured pose), which is what the recorder stores after the step
    object_poses/<object>    T_world_obj of every task object
    subtask_term_signals/*   the task's signals in the restored state
    gripper_action           the action's gripper command a[6]

The input needs `data/<demo>/states` [T, S] (MuJoCo's integration state, `ManipulationEnv.get_state`) and
`actions` [T, 7] of one of mgtorch's tasks. Everything else it holds is kept (demo names, masks, attributes,
observations); missing observations are rebuilt from the restored states, missing rewards are the task's success
in the next state, missing dones mark the last step. The output is written atomically (a copy, then a rename).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import h5py
import mujoco
import numpy as np
from tqdm import tqdm

from mgtorch.datagen.source import load_source_demos
from mgtorch.envs.base import STATE_SPEC, ManipulationEnv
from mgtorch.envs.bimanual.registry import is_bimanual
from mgtorch.envs.registry import get_task, task_names
from mgtorch.errors import ConfigError, DatasetError, MGTorchError
from mgtorch.geometry_np import make_pose

# each arm's datagen_info (eef_pose [T, 2, 4, 4], gripper_action [T, 2]) is not rebuilt from states here
TWO_ARM = ("prepare_source imports single-arm demos only (--task one of the single-arm tasks); two-arm source demos "
           "are recorded with their datagen_info by `python generate.py task=<two-arm task>` (it records them when "
           "the source file is missing) or mgtorch.demos.bimanual.record_bimanual_sources")


def _restore(env: ManipulationEnv, state: np.ndarray, first: bool) -> None:
    """Restore `state`. After the first step MuJoCo's own call, not `set_state`: that one also restarts the
    observed quaternions' sign continuity (`ManipulationEnv.observed_quat`), which rebuilt observations keep."""
    if first:
        env.set_state(state)
    else:
        mujoco.mj_setState(env.model, env.data, state, STATE_SPEC)
        mujoco.mj_forward(env.model, env.data)


def replay_info(env: ManipulationEnv, states: np.ndarray, actions: np.ndarray, with_obs: bool = False
                ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(datagen_info, observations) of a demo of states [T, S] and actions [T, 7] (module docstring); the
    observations only with `with_obs` (else {})."""
    T = len(states)
    info: dict[str, list] = {"eef_pose": [], "target_pose": []}
    obs: dict[str, list] = {}
    for t in range(T):
        _restore(env, states[t], first=t == 0)
        info["eef_pose"].append(env.eef_pose())
        p, R = env.controller.delta_to_target(env.data, actions[t])
        info["target_pose"].append(make_pose(p, R))
        for name in env.task.objects:
            info.setdefault(f"object_poses/{name}", []).append(env.object_pose(name))
        for name, value in env.task.subtask_signals(env).items():
            info.setdefault(f"subtask_term_signals/{name}", []).append(float(value))
        if with_obs:
            for key, value in env.observation().items():
                obs.setdefault(key, []).append(value)
    out = {k: np.asarray(v, dtype=np.float64) for k, v in info.items()}
    out["gripper_action"] = np.asarray(actions[:, 6:7], dtype=np.float64)
    return out, {k: np.stack(v) for k, v in obs.items()}


def _rewards(env: ManipulationEnv, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Success after each step: in the next recorded state, and after the last action simulated once."""
    rewards = np.zeros(len(states))
    for t in range(1, len(states)):
        env.set_state(states[t])
        rewards[t - 1] = float(env.is_success())
    env.set_state(states[-1])
    rewards[-1] = float(env.act(actions[-1]))
    return rewards


def _environment(data: h5py.Group, path: Path, task: str, variant: str) -> ManipulationEnv:
    """The environment the demos were recorded in: from env_args when mgtorch wrote them (controller settings
    included), else the task's defaults. Two-arm demos are refused (TWO_ARM)."""
    env_args = json.loads(data.attrs["env_args"]) if "env_args" in data.attrs else {}
    if is_bimanual(task) or env_args.get("type") == "mgtorch_bimanual":
        raise ConfigError(f"{path}: {TWO_ARM}")
    get_task(task, variant)  # an unknown task or variant fails here, naming the known ones
    if env_args.get("type") == "mgtorch":
        if env_args.get("env_name") != task:
            raise ConfigError(f"{path} was recorded in task {env_args.get('env_name')!r}, not {task!r}; pass "
                              f"--task {env_args.get('env_name')}")
        return ManipulationEnv(**env_args.get("env_kwargs", {}))
    return ManipulationEnv(task=task, variant=variant)


def _demo_arrays(g: h5py.Group, where: str, env: ManipulationEnv) -> tuple[np.ndarray, np.ndarray]:
    if "states" not in g or "actions" not in g:
        raise DatasetError(f"{where} lacks {'states' if 'states' not in g else 'actions'}; a demo to import needs "
                           f"states [T, S] and actions [T, 7]")
    states, actions = g["states"][()], g["actions"][()]
    if states.ndim != 2 or states.shape[1] != env.state_size or actions.shape != (len(states), 7):
        raise DatasetError(f"{where}: states {list(states.shape)} and actions {list(actions.shape)} do not fit task "
                           f"{env.task.name!r} (states [T, {env.state_size}], MuJoCo's integration state, and "
                           f"actions [T, 7]); was it recorded in another task or model?")
    if not np.isfinite(states).all() or not np.isfinite(actions).all():
        raise DatasetError(f"{where}: states or actions hold NaN or inf; drop this demo or re-record it")
    return states, actions


def prepare_source(src: str | Path, out: str | Path, task: str, variant: str = "D0", overwrite: bool = False,
                   progress: bool = True) -> Path:
    """Write `out`: `src` with the datagen_info of every demo recorded (module docstring). Returns `out`."""
    src, out = Path(src), Path(out)
    if not src.is_file():
        raise DatasetError(f"{src} not found; give the robomimic HDF5 to import")
    if out.resolve() == src.resolve():
        raise ConfigError(f"OUT is SRC ({src}); write the source file to a new path")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f"{out.name}.tmp-{os.getpid()}")
    shutil.copyfile(src, tmp)
    try:
        with h5py.File(tmp, "r+") as f:
            data = f.get("data")
            if not isinstance(data, h5py.Group) or not any(isinstance(g, h5py.Group) for g in data.values()):
                raise DatasetError(f"{src} has no demos under 'data' (a robomimic file holds data/demo_<i>)")
            env = _environment(data, src, task, variant)
            total = 0
            names = [n for n in data if isinstance(data[n], h5py.Group)]
            for name in tqdm(names, desc=f"importing {src.name}", disable=not progress, unit="demo"):
                g, where = data[name], f"{src}:{name}"
                if "datagen_info" in g:
                    if not overwrite:
                        raise DatasetError(f"{where} already holds datagen_info; pass --overwrite to record it "
                                           f"again, or use the file as a source as it is")
                    del g["datagen_info"]
                states, actions = _demo_arrays(g, where, env)
                info, obs = replay_info(env, states, actions, with_obs="obs" not in g)
                for key, value in info.items():
                    g.create_dataset(f"datagen_info/{key}", data=value)
                for key, value in obs.items():  # o_{t+1} with the last repeated, as the dataset writer does
                    g.create_dataset(f"obs/{key}", data=value)
                    g.create_dataset(f"next_obs/{key}", data=np.concatenate([value[1:], value[-1:]]))
                if "rewards" not in g:
                    g.create_dataset("rewards", data=_rewards(env, states, actions))
                if "dones" not in g:
                    g.create_dataset("dones", data=(np.arange(len(states)) == len(states) - 1).astype(np.int64))
                g.attrs["num_samples"] = len(states)
                total += len(states)
            data.attrs["total"] = total
            if json.loads(data.attrs.get("env_args", "{}")).get("type") != "mgtorch":
                if "env_args" in data.attrs:
                    data.attrs["source_env_args"] = data.attrs["env_args"]
                data.attrs["env_args"] = json.dumps(env.env_args())
            data.attrs["datagen_info_from"] = "prepare_source"
        load_source_demos(tmp, env.task)  # the result must be a source file generation accepts
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mgtorch.datagen.prepare_source",
                                     description="Record datagen_info for demos of one of mgtorch's tasks "
                                                 "(states + actions), making them a source file.")
    parser.add_argument("src", type=Path, help="robomimic HDF5 recorded in the task's environment")
    parser.add_argument("out", type=Path, help="the source file to write")
    parser.add_argument("--task", required=True, help=f"one of {task_names()}")
    parser.add_argument("--variant", default="D0", help="the variant, when the file's env_args do not say it")
    parser.add_argument("--overwrite", action="store_true", help="record datagen_info again where a demo has it")
    args = parser.parse_args(argv)
    try:
        path = prepare_source(args.src, args.out, args.task, args.variant, args.overwrite)
    except MGTorchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"[mgtorch] source file with datagen_info: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
