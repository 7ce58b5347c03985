"""Image policies end to end on a real file with rendered camera frames: the frame store, a fixed-batch overfit,
checkpoint round trips, the trainer and an evaluation rollout with cameras."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from mgtorch.errors import ConfigError, DatasetError
from mgtorch.training.checkpoint_eval import evaluate_checkpoint
from mgtorch.training.image_dataset import ImageSequenceDataset, policy_dataset, with_image_size
from mgtorch.training.trainer import PolicySelect, TrainConfig, train
from models.checkpoint import load_policy, save_policy
from models.image_policies import BCRNNImageConfig, DiffusionImageConfig
from models.optim import make_optimizer
from models.registry import make_config, make_policy
from tests.image_files import CAMERAS, with_camera_frames

SIZE, STEPS = 40, 24  # 40 px: the smallest frames whose crops leave ResNet-18 a 2 x 2 map (tests/test_vision.py)
# CPU-small networks; the encoders are the real ResNet-18 trunks
SMALL = {"bc_rnn_image": {"rnn_hidden_dim": 32, "seq_len": 3, "lr": 1e-3},
         "diffusion_image": {"down_dims": [32, 64], "diffusion_step_embed_dim": 32, "horizon": 8, "n_action_steps": 4,
                             "num_inference_steps": 2, "prediction_type": "sample", "lr": 1e-3, "lr_warmup_steps": 0}}
NAMES = sorted(SMALL)


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def image_file(demo_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two Stack D0 demos cut to 24 steps, with both cameras rendered at 40 x 40 from their states."""
    return with_camera_frames(demo_file, tmp_path_factory.mktemp("img") / "img.hdf5", size=SIZE, demos=2,
                              steps=STEPS)


def _config(name: str, **extra: object):
    return make_config(name, {**SMALL[name], "image_size": SIZE, **extra})


def test_configs_carry_the_papers_defaults() -> None:
    rnn, dp = BCRNNImageConfig(), DiffusionImageConfig()
    assert (rnn.rnn_hidden_dim, rnn.rnn_num_layers, rnn.gmm_num_modes, rnn.lr, rnn.seq_len) == (1000, 2, 5, 1e-4, 10)
    assert (rnn.trunk_norm, rnn.pixel_range, rnn.num_kp, rnn.feature_dim) == ("batch", "unit", 32, 64)
    assert (dp.trunk_norm, dp.pixel_range, dp.down_dims, dp.diffusion_step_embed_dim) == (
        "group", "symmetric", (512, 1024, 2048), 128)
    assert rnn.cameras == dp.cameras == CAMERAS
    assert dataclasses.replace(rnn, image_size=84).crop == 76 and dataclasses.replace(rnn, image_size=40).crop == 36
    with pytest.raises(ConfigError, match="cameras must be a non-empty list"):
        BCRNNImageConfig(cameras="agentview")
    with pytest.raises(ConfigError, match="image_size is 0"):
        make_policy("bc_rnn_image", {}, 9, 7)


def test_policy_files_compose_with_their_batch_sizes() -> None:
    import train as _entry  # noqa: F401  (registers the schema, as the entry point does)

    with initialize_config_dir(config_dir=str(Path(__file__).parents[1] / "conf"), version_base="1.3"):
        assert compose("train", overrides=["policy=bc_rnn_image"]).batch_size == 16  # robomimic's image batch
        assert compose("train", overrides=["policy=diffusion_image"]).batch_size == 64
        assert compose("train", overrides=["policy=bc_rnn_image", "batch_size=4"]).batch_size == 4
        assert compose("train", overrides=["policy=bc_rnn"]).batch_size == 64


def test_frames_are_the_files_read_once_and_gathered_per_window(image_file: Path) -> None:
    ds = policy_dataset(image_file, _config("diffusion_image"), "all")
    assert isinstance(ds, ImageSequenceDataset) and ds.image_size == SIZE and ds.image_steps == 2
    assert ds.obs_dim == 3 + 4 + 2  # eef pos, eef quat, gripper: the proprioception beside the images
    with h5py.File(image_file) as f:
        stored = {k: f[f"data/demo_1/obs/{k}_image"][()] for k in CAMERAS}
    first = ds.index.index((1, -1))  # demo_1's window hanging one step over its start (pad_before = 1)
    batch = ds.batch([first, first + 5])
    for camera in CAMERAS:
        frames = batch[f"{camera}_image"]
        assert frames.dtype == torch.uint8 and frames.shape == (2, 2, SIZE, SIZE, 3)
        assert np.array_equal(frames[0, 0].numpy(), stored[camera][0])  # the padded step repeats the first frame
        assert np.array_equal(frames[0, 1].numpy(), stored[camera][0])
        assert np.array_equal(frames[1].numpy(), stored[camera][4:6])
    item = ds[first + 5]
    assert torch.equal(item["obs"], batch["obs"][1]) and torch.equal(item["agentview_image"],
                                                                     batch["agentview_image"][1])


def test_missing_cameras_and_the_memory_budget_are_clear_errors(demo_file: Path, image_file: Path) -> None:
    with pytest.raises(DatasetError, match=r"no camera observation\(s\) \['agentview_image', "
                                           r"'robot0_eye_in_hand_image'\] \(obs keys found: \['object', .*"
                                           r"python -m mgtorch\.render\.states_to_obs .*--cameras agentview "
                                           r"robot0_eye_in_hand --size 84"):
        policy_dataset(demo_file, _config("bc_rnn_image"), "train")
    with pytest.raises(DatasetError, match=r"take 0\.00 GB as uint8, over the 0\.00 GB left of "
                                           r"data\.image_memory_gb"):
        policy_dataset(image_file, _config("bc_rnn_image"), "all", memory_gb=1e-6)
    with pytest.raises(DatasetError, match="image_size=84 but .* frames are 40 x 40"):
        with_image_size(_config("bc_rnn_image", image_size=84), policy_dataset(image_file, _config("bc_rnn_image"),
                                                                                "all"))


@pytest.mark.parametrize("name", NAMES)
def test_loss_falls_on_a_fixed_batch_and_a_checkpoint_acts_identically(name: str, image_file: Path,
                                                                       tmp_path: Path) -> None:
    torch.manual_seed(0)
    cfg = _config(name, cameras=["agentview"])  # one camera: half the trunk work on a 2-core machine
    ds = policy_dataset(image_file, cfg, "all")
    policy = make_policy(name, cfg, ds.obs_dim, ds.action_dim)
    policy.fit_normalizers(*ds.all_steps())
    optimizer = make_optimizer(policy)
    batch = ds.batch(list(range(0, len(ds), len(ds) // 4))[:4])
    losses = []
    for _ in range(20):
        loss = policy.compute_loss(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        policy.after_optimizer_step()
        losses.append(loss.item())
    assert all(math.isfinite(v) for v in losses)
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    # GMM negative log-likelihood (nats, may go below 0) / diffusion's x0 mean squared error
    assert (last < first - 0.5) if name == "bc_rnn_image" else (last < 0.7 * first), losses
    trunk = policy.obs_encoder.encoders["agentview"].trunk[0].weight
    assert trunk.grad is not None and trunk.grad.abs().sum() > 0

    path = save_policy(tmp_path / "p.pt", name, cfg, policy)
    again, meta = load_policy(path)
    assert meta["config"]["cameras"] == ("agentview",) and meta["config"]["image_size"] == SIZE
    obs = {"obs": batch["obs"][:, 0], **{k: v[:, 0] for k, v in batch.items() if k.endswith("_image")}}
    outs = []
    for p in (policy.eval(), again):
        p.reset()
        outs.append(torch.stack([p.act(obs, generator=torch.Generator().manual_seed(0)) for _ in range(3)]))
    assert outs[0].shape == (3, 4, 7) and torch.equal(outs[0], outs[1])


@pytest.mark.parametrize("name", NAMES)
def test_train_then_evaluate_with_cameras(name: str, image_file: Path, tmp_path: Path) -> None:
    cfg = TrainConfig(policy=PolicySelect(name, {k: v for k, v in SMALL[name].items()}), steps=4, batch_size=4,
                      eval_every=0, eval_episodes=2, eval_horizon=3, out=str(tmp_path / "run"), progress=False,
                      wandb="disabled")
    cfg.data.path = str(image_file)
    summary = train(cfg)  # one held-out demo: validation loss on its frames too
    assert summary["steps"] == 4 and math.isfinite(summary["loss"]) and math.isfinite(summary["valid_loss"])
    assert summary["policy_config"]["image_size"] == SIZE and summary["success_rate"] == 0.0
    policy, meta = load_policy(summary["last"])
    assert policy.cameras == CAMERAS and policy.cfg.image_size == SIZE
    # train()'s rollouts (2 in lockstep) and mode=eval's render the checkpoint's cameras at its size: act() would
    # refuse other frames
    result = evaluate_checkpoint(dataclasses.replace(cfg, mode="eval", ckpt=summary["best"]))
    assert result["policy"] == name and result["success_rate"] == 0.0 and result["eval_horizon"] == 3
