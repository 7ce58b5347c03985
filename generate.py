"""Generate a dataset from a handful of source demos: `python generate.py` (see conf/generate.yaml)."""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from mgtorch.cli import register_schema, run_cli, to_typed
from mgtorch.datagen.config import AdaptConfig, DatagenConfig, GenerateConfig
from mgtorch.datagen.runner import resolve_paths, run_generation
from mgtorch.envs.config import TaskConfig
from mgtorch.runs import json_text

ConfigStore.instance().store(name="generate_schema", node=GenerateConfig)
register_schema(TaskConfig, AdaptConfig, DatagenConfig)


@hydra.main(config_path="conf", config_name="generate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    def job() -> None:
        gcfg = to_typed(cfg, GenerateConfig)
        _, out = resolve_paths(gcfg)
        stats = run_generation(gcfg, config_yaml=OmegaConf.to_yaml(cfg))
        print(json_text({k: stats[k] for k in ("success_rate", "num_success", "num_attempts", "num_problematic",
                                                "problematic_reasons", "subtask_failures", "demos_per_min")}))
        print(f"[mgtorch] demos: {stats['demo_file']}\n[mgtorch] stats: {Path(out) / 'stats.json'}\n"
              f"[mgtorch] config: {Path(out) / 'config.yaml'}")

    run_cli(job)


if __name__ == "__main__":
    main()
