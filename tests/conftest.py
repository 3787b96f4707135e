"""Fixtures shared by the test modules: the converted LASA datasets and tiny trained RFMP checkpoints, made once per
pytest worker (`make test` runs one per core)."""

from collections.abc import Callable
from pathlib import Path

import pytest
from helpers.commands import BIN, run

from lerobot_rfmp.datasets.convert_lasa import convert_lasa
from lerobot_rfmp.lasa import VARIANT_SPECS


@pytest.fixture(scope="session")
def sshape_dataset(tmp_path_factory) -> Callable[..., Path]:
    """`sshape_dataset(variant, images=True, environment_state=False)`: the root of the LASA Sshape converted with
    those options, converted on first use and shared by every test after it (tests only read it)."""
    converted: dict[tuple, Path] = {}

    def get(variant: str, images: bool = True, environment_state: bool = False) -> Path:
        key = (variant, images, environment_state)
        if key not in converted:
            name = f"sshape_{variant}" + ("_images" if images else "") + ("_envstate" if environment_state else "")
            root = tmp_path_factory.mktemp("datasets") / name
            converted[key] = convert_lasa("Sshape", variant, root, images=images, environment_state=environment_state)
        return converted[key]

    return get


@pytest.fixture(scope="session")
def rfmp_checkpoint(tmp_path_factory, sshape_dataset) -> Callable[..., Path]:
    """`rfmp_checkpoint(variant, *flags)`: the `pretrained_model` of a 20-step `lerobot-train --policy.type=rfmp
    --policy.manifold=VARIANT_SPECS[variant]` with the further `flags` on the state-only LASA Sshape of that variant (untrained,
    but a real checkpoint), trained on first use and shared by every test after it (tests only read it)."""
    trained: dict[tuple[str, ...], Path] = {}

    def get(variant: str, *flags: str) -> Path:
        key = (variant, *flags)
        if key not in trained:
            output_dir = tmp_path_factory.mktemp("checkpoints") / f"rfmp_{variant}"
            run(
                BIN / "lerobot-train",
                "--policy.type=rfmp",
                f"--policy.manifold={VARIANT_SPECS[variant]}",
                f"--dataset.repo_id=local/lasa_sshape_{variant}",
                f"--dataset.root={sshape_dataset(variant, images=False)}",
                "--policy.device=cpu",
                "--policy.push_to_hub=false",
                "--policy.references_per_sample=16",
                "--steps=20",
                "--batch_size=4",
                "--save_freq=20",
                "--env_eval_freq=0",
                "--num_workers=0",
                "--wandb.enable=false",
                f"--output_dir={output_dir}",
                *flags,
            )
            trained[key] = output_dir / "checkpoints" / "last" / "pretrained_model"
        return trained[key]

    return get


@pytest.fixture(scope="session")
def robot_dataset(tmp_path_factory) -> Path:
    """The root of a small recording shaped like a user's robot (two RGB cameras at 96x96, six joints), written with
    LeRobot's API once per worker (tests only read it)."""
    from experiments.robot_dataset import write_robot_dataset

    root = tmp_path_factory.mktemp("datasets") / "robot"
    write_robot_dataset(root, episodes=3, frames=40)
    return root
