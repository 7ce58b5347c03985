"""Training metrics in wandb: the mode check, and an offline run read back record by record."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

from mgtorch.errors import ConfigError
from mgtorch.training.trainer import TrainConfig, train
from tests.training_runs import records, tiny_cfg


def test_wandb_mode_is_checked() -> None:
    with pytest.raises(ConfigError, match=r"wandb must be one of \['disabled', 'offline', 'online'\]"):
        TrainConfig(wandb="cloud")


def read_wandb_records(path: Path) -> list:
    """Records of an offline run file (run-<id>.wandb): a 7-byte header, then LevelDB-log framed protobufs."""
    from wandb.proto import wandb_internal_pb2

    raw = path.read_bytes()
    assert raw[:4] == b":W&B"
    pos, block, chunk, out = 7, 32768, b"", []
    while pos + 7 <= len(raw):
        if block - pos % block < 7:  # too little room left for a header: the block is padded
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", raw[pos : pos + 7])
        if kind == 0:  # zero type: padding or space written ahead; LevelDB readers skip the rest of the block
            pos += block - pos % block
            continue
        chunk += raw[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # FULL or LAST fragment
            record = wandb_internal_pb2.Record()
            record.ParseFromString(chunk)
            out.append(record)
            chunk = b""
    return out


def test_wandb_offline_logs_the_metrics(demo_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("wandb")
    out = tmp_path / "wb"
    summary = train(tiny_cfg("bc", demo_file, out, steps=5, eval_every=0, eval_episodes=1, eval_horizon=5,
                             wandb="offline"))
    runs = sorted((out / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    files = list(runs[0].glob("run-*.wandb"))
    assert len(files) == 1
    recs = read_wandb_records(files[0])
    run = next(r.run for r in recs if r.WhichOneof("record_type") == "run")
    assert (run.project, run.run_group, run.display_name) == ("mgtorch", "stack_D0_bc", "stack_D0_bc_seed0")
    config = {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in run.config.update}
    assert config["policy"]["name"] == "bc" and config["policy_config"]["hidden_dims"] == [32]
    history = [{item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in r.history.item}
               for r in recs if r.WhichOneof("record_type") == "history"]
    logged = records(out)
    assert [h["_step"] for h in history] == [r["step"] for r in logged] == [1, 2, 3, 4, 5]
    for h, r in zip(history, logged, strict=True):
        assert {k: h[k] for k in r if k != "step"} == {k: v for k, v in r.items() if k != "step"}
    assert history[-1]["success_rate"] == summary["success_rate"]
