"""`lerobot-train --resume=true` continues an RFMP run: the EMA weights, their update count and the optimizer state
come back, and the resumed run should end where the uninterrupted one does (fixed seed).

LeRobot restores the global torch RNG from the checkpoint before it creates the DataLoader iterator, and creating an
iterator draws one number from the global generator (the workers' base seed, drawn even with `num_workers=0`); the
uninterrupted run drew it at step 0. RFMP therefore takes its training draws (flow times, base samples, context gaps,
state noise) from a generator of its own, seeded by a saved seed and the update count, and the resumed run is exact.
With the iterator's draw kept off the global generator, even the global generator's state matches, which shows that
everything the checkpoint holds comes back.

Both runs are LeRobot's real training loop (`lerobot.scripts.lerobot_train.train`, parsing `sys.argv` as the CLI
does), in this process: a subprocess would spend most of its time importing.
"""

import os
import shutil
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

STEPS, SAVE_FREQ = 12, 6


def _train(monkeypatch, argv: list[str]) -> None:
    from lerobot.scripts.lerobot_train import train

    monkeypatch.setattr(sys, "argv", ["lerobot-train", *argv])
    train()


def _checkpoint(output_dir: Path, step: int) -> Path:
    return output_dir / "checkpoints" / f"{step:06d}"


def _assert_same_tensors(first: Path, second: Path) -> None:
    a, b = load_file(str(first)), load_file(str(second))
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=f"{key} of {first.name}")


def _train_and_resume(tmp_path: Path, monkeypatch, dataset_root: Path) -> tuple[Path, Path]:
    """(uninterrupted, resumed) final checkpoints: STEPS steps, and SAVE_FREQ steps then a resume to STEPS."""
    monkeypatch.setenv("WANDB_MODE", "disabled")
    uninterrupted, resumed = tmp_path / "uninterrupted", tmp_path / "resumed"
    _train(
        monkeypatch,
        [
            "--policy.type=rfmp",
            "--dataset.repo_id=local/lasa_sshape_euclidean",
            f"--dataset.root={dataset_root}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.references_per_sample=4",
            "--policy.context_window=8",
            # A fast EMA, so that the EMA weights differ visibly from the trained ones within a few steps.
            "--policy.ema_decay=0.5",
            f"--steps={STEPS}",
            "--batch_size=4",
            f"--save_freq={SAVE_FREQ}",
            f"--log_freq={SAVE_FREQ}",
            "--env_eval_freq=0",
            "--num_workers=0",
            "--seed=7",
            "--wandb.enable=false",
            f"--output_dir={uninterrupted}",
        ],
    )

    # The interrupted run: the uninterrupted one as it was on disk after step SAVE_FREQ.
    shutil.copytree(uninterrupted, resumed, symlinks=True)
    shutil.rmtree(_checkpoint(resumed, STEPS))
    last = resumed / "checkpoints" / "last"
    last.unlink()
    os.symlink(_checkpoint(resumed, SAVE_FREQ).name, last)
    config = last / "pretrained_model" / "train_config.json"
    config.write_text(config.read_text().replace(str(uninterrupted), str(resumed)))
    _train(monkeypatch, [f"--config_path={config}", "--resume=true"])
    return _checkpoint(uninterrupted, STEPS), _checkpoint(resumed, STEPS)


def _assert_same_run(reference: Path, final: Path, same_global_rng: bool = True) -> None:
    weights = load_file(str(final / "pretrained_model" / "model.safetensors"))
    assert int(weights["ema_updates"]) == STEPS, "the EMA update count continues from the checkpoint"
    trained = {key.removeprefix("model."): value for key, value in weights.items() if key.startswith("model.")}
    averaged = {key.removeprefix("ema_model."): value for key, value in weights.items() if key.startswith("ema_model.")}
    assert trained.keys() == averaged.keys()
    assert any(not torch.equal(trained[key], averaged[key]) for key in trained), "the EMA weights are their own"
    # Same trained weights, EMA weights and update count, same optimizer moments and step, same RNG state.
    for name in ("pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors"):
        _assert_same_tensors(reference / name, final / name)
    if same_global_rng:
        _assert_same_tensors(
            reference / "training_state/rng_state.safetensors", final / "training_state/rng_state.safetensors"
        )


@pytest.mark.slow
def test_resume_restores_ema_optimizer_and_rng_exactly(tmp_path, monkeypatch, sshape_dataset):
    """With the DataLoader iterator's seed draw kept off the global generator, the resumed run is exact."""
    create_iterator = torch.utils.data.dataloader._BaseDataLoaderIter.__init__

    def create_iterator_off_the_global_generator(self, loader):
        with torch.random.fork_rng(devices=[]):
            create_iterator(self, loader)

    monkeypatch.setattr(
        torch.utils.data.dataloader._BaseDataLoaderIter, "__init__", create_iterator_off_the_global_generator
    )
    _assert_same_run(*_train_and_resume(tmp_path, monkeypatch, sshape_dataset("euclidean", images=False)))


@pytest.mark.slow
def test_resumed_run_continues_the_uninterrupted_one(tmp_path, monkeypatch, sshape_dataset):
    """RFMP's training draws come from its own generator, seeded by the update count, so the DataLoader's extra
    draw from the global generator at resume changes nothing but the global generator's state."""
    _assert_same_run(
        *_train_and_resume(tmp_path, monkeypatch, sshape_dataset("euclidean", images=False)), same_global_rng=False
    )
