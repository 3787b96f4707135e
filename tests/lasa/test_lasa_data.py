"""The LASA demonstrations and their projection on S^2."""

import numpy as np
import pytest

from lerobot_rfmp.lasa import (
    AVAILABLE_SHAPES,
    LASA_SHAPES,
    VARIANTS,
    load_demonstrations,
    project_to_sphere,
    projection_centre,
    unproject_from_sphere,
)
from lerobot_rfmp.lasa.data import parse_task_description, task_description


def test_shape_names():
    assert len(LASA_SHAPES) == 30
    assert list(LASA_SHAPES) == sorted(LASA_SHAPES)
    assert {"Sshape", "WShape", "LShape"} <= set(LASA_SHAPES)
    assert AVAILABLE_SHAPES == (*LASA_SHAPES, "Multi_L")
    assert VARIANTS == ("euclidean", "sphere")


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("shape", ["Sshape", "GShape", "Multi_L"])
def test_demonstrations(shape, variant):
    demos = load_demonstrations(shape, variant)
    dim = 2 if variant == "euclidean" else 3
    n_demos = 14 if shape == "Multi_L" else 7
    assert demos.positions.shape == (n_demos, 200, dim)
    assert demos.positions.dtype == np.float64
    assert demos.goal.shape == (dim,)
    assert isinstance(demos.fps, int) and 20 <= demos.fps <= 90
    # Every demonstration ends exactly on the shared goal.
    np.testing.assert_allclose(demos.positions[:, -1], np.broadcast_to(demos.goal, (n_demos, dim)), atol=1e-12)
    if variant == "sphere":
        np.testing.assert_allclose(np.linalg.norm(demos.positions, axis=-1), 1.0, atol=1e-12)


def test_planar_demonstrations_are_every_fifth_raw_point():
    demos = load_demonstrations("Sshape", "euclidean")
    np.testing.assert_array_equal(demos.goal, [0.0, 0.0])
    # Raw LASA: about 50 mm wide, consecutive subsampled points a fraction of a millimetre to a few mm apart.
    assert 30 < np.ptp(demos.positions[..., 0]) < 70
    assert np.linalg.norm(np.diff(demos.positions, axis=1), axis=-1).max() < 5
    assert demos.fps == 43  # 1 / (5 * 0.00462 s)


def test_multi_l_is_lshape_and_its_mirror_image():
    lshape = load_demonstrations("LShape", "euclidean").positions
    multi = load_demonstrations("Multi_L", "euclidean").positions
    np.testing.assert_array_equal(multi[:7], lshape)
    np.testing.assert_array_equal(multi[7:], lshape * [-1.0, 1.0])


def test_sphere_projection_uses_the_dataset_mean_and_inverts():
    planar = load_demonstrations("GShape", "euclidean").positions
    sphere = load_demonstrations("GShape", "sphere").positions
    centre = projection_centre(planar)
    np.testing.assert_allclose(centre, planar.reshape(-1, 2).mean(axis=0))
    np.testing.assert_allclose(sphere, project_to_sphere(planar, centre))
    np.testing.assert_allclose(unproject_from_sphere(sphere, centre), planar, atol=1e-9)
    # The reference scale puts the shape at most about 70 degrees from the north pole.
    assert 50 < np.degrees(np.arccos(sphere[..., 2].min())) < 75


def test_unproject_rejects_the_lower_hemisphere():
    with pytest.raises(ValueError, match="upper hemisphere"):
        unproject_from_sphere(np.array([0.0, 0.0, -1.0]), np.zeros(2))


def test_results_are_cached_and_read_only():
    demos = load_demonstrations("Sshape", "sphere")
    assert load_demonstrations("Sshape", "sphere") is demos
    with pytest.raises(ValueError):
        demos.positions[0, 0, 0] = 1.0


@pytest.mark.parametrize(("shape", "variant", "message"), [("Foo", "sphere", "shape"), ("Sshape", "torus", "variant")])
def test_unknown_names(shape, variant, message):
    with pytest.raises(ValueError, match=rf"Unknown LASA {message} .*Valid names: .*"):
        load_demonstrations(shape, variant)


@pytest.mark.parametrize("shape, variant", [("Sshape", "euclidean"), ("Multi_Models_1", "sphere")])
def test_task_descriptions_parse_back(shape, variant):
    task = task_description(shape, variant)
    assert parse_task_description(task) == (shape, variant)
    for other in ("Pick up the cube", task + " twice", task.replace(shape, "two words")):
        assert parse_task_description(other) is None
