"""Fixtures shared by the test modules: the converted LASA datasets, made once per test run."""

from collections.abc import Callable
from pathlib import Path

import pytest

from lerobot_rfmp.datasets.convert_lasa import convert_lasa


@pytest.fixture(scope="session")
def sshape_dataset(tmp_path_factory) -> Callable[..., Path]:
    """`sshape_dataset(manifold, images=True, environment_state=False)`: the root of the LASA Sshape converted with
    those options, converted on first use and shared by every test after it (tests only read it)."""
    converted: dict[tuple, Path] = {}

    def get(manifold: str, images: bool = True, environment_state: bool = False) -> Path:
        key = (manifold, images, environment_state)
        if key not in converted:
            name = f"sshape_{manifold}" + ("_images" if images else "") + ("_envstate" if environment_state else "")
            root = tmp_path_factory.mktemp("datasets") / name
            converted[key] = convert_lasa("Sshape", manifold, root, images=images, environment_state=environment_state)
        return converted[key]

    return get
