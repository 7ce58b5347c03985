"""Train an imitation policy on a generated dataset: `python train.py task=square policy=diffusion`.

`python train.py mode=eval ckpt=<file.pt> [task.variant=...] [eval_episodes=N]` rolls a checkpoint out alone, in the
task it was trained on unless the command line says otherwise;
`resume=true` continues a run from `<out>/last.pt`; `-m seed=0,1,2` sweeps seeds (aggregate them with
`python -m mgtorch.training.report data/runs`).
See conf/train.yaml; the schema is mgtorch/training/trainer.py (TrainConfig).
"""

from __future__ import annotations

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from mgtorch.cli import register_schema, run_cli, to_typed
from mgtorch.envs.config import TaskConfig
from mgtorch.runs import json_text
from mgtorch.training.checkpoint_eval import evaluate_checkpoint
from mgtorch.training.trainer import DataConfig, PolicySelect, TrainConfig, train

ConfigStore.instance().store(name="train_schema", node=TrainConfig)
register_schema(TaskConfig, PolicySelect, DataConfig)


def _override_keys() -> set[str]:
    """The config keys this run's command line sets (``task``, ``task.variant``, ...)."""
    return {o.split("=", 1)[0].lstrip("+~") for o in HydraConfig.get().overrides.task}


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    def job() -> None:
        tcfg = to_typed(cfg, TrainConfig)  # its threads= (default 1) is applied by train / evaluate_checkpoint
        summary = evaluate_checkpoint(tcfg, _override_keys()) if tcfg.mode == "eval" else train(tcfg)
        print(json_text(summary))

    run_cli(job)


if __name__ == "__main__":
    main()
