"""The observation image, the RGB cameras and the scene renderer."""

import numpy as np
import pytest

from lerobot_rfmp.lasa import VARIANTS, load_demonstrations, render_observation_image, render_scene
from lerobot_rfmp.lasa.rendering import check_camera_names, render_camera


@pytest.fixture(params=VARIANTS)
def sshape(request):
    return load_demonstrations("Sshape", request.param)


def test_observation_shape_and_equal_channels(sshape):
    image = render_observation_image(sshape.positions[0, :100], sshape.variant, sshape.positions)
    assert image.shape == (48, 48, 3)
    assert image.dtype == np.uint8
    np.testing.assert_array_equal(image[..., 0], image[..., 1])
    np.testing.assert_array_equal(image[..., 0], image[..., 2])


def test_start_is_blank_and_the_background_is_not_modified(sshape):
    demos = sshape.positions
    empty = render_observation_image(demos[0, :0], sshape.variant, demos)
    np.testing.assert_array_equal(render_observation_image(demos[0, :1], sshape.variant, demos), empty)
    render_observation_image(demos[0], sshape.variant, demos)
    np.testing.assert_array_equal(render_observation_image(demos[0, :1], sshape.variant, demos), empty)
    if sshape.variant == "euclidean":
        assert np.all(empty == 255)
    else:
        # A shaded grey disc on white: the centre is grey, the corners white.
        assert 100 < empty[24, 24, 0] < 250
        assert np.all(empty[0, 0] == 255)


def test_path_pixels_are_drawn(sshape):
    demos = sshape.positions
    empty = render_observation_image(demos[0, :1], sshape.variant, demos)
    short = render_observation_image(demos[0, :50], sshape.variant, demos)
    full = render_observation_image(demos[0], sshape.variant, demos)
    inked_short, inked_full = (np.sum(image[..., 0] < empty[..., 0] - 64) for image in (short, full))
    assert 10 < inked_short < inked_full
    assert full.min() < 40  # high contrast: the line is nearly black


def test_the_same_path_gives_the_same_picture(sshape):
    demos = sshape.positions
    path = np.array(demos[3, :120], dtype=np.float32)  # float32, as the environment stores it
    np.testing.assert_array_equal(
        render_observation_image(path, sshape.variant, demos),
        render_observation_image(demos[3, :120], sshape.variant, demos),
    )


def test_far_side_of_the_sphere_is_hidden():
    sshape = load_demonstrations("Sshape", "sphere")
    demos = sshape.positions
    empty = render_observation_image(demos[0, :0], "sphere", demos)
    np.testing.assert_array_equal(render_observation_image(-demos[0], "sphere", demos), empty)


@pytest.mark.parametrize("size", [256, 384])
def test_scene(sshape, size):
    scene = render_scene(sshape.positions[0, :80], sshape.variant, sshape.positions, sshape.goal, size=size)
    assert scene.shape == (size, size, 3)
    assert scene.dtype == np.uint8
    # The rollout is coloured: some pixels are far from grey.
    assert np.any(scene[..., 2].astype(int) - scene[..., 0] > 80)


def test_unknown_variant():
    with pytest.raises(ValueError, match="Unknown variant"):
        render_observation_image(np.zeros((2, 2)), "torus", np.zeros((1, 2, 2)))


@pytest.mark.parametrize("variant", VARIANTS)
def test_cameras_see_the_path_in_colour_and_the_wrist_follows_the_current_point(variant):
    demos = load_demonstrations("Sshape", variant).positions
    path = demos[0, :100]
    full = render_camera(path, variant, demos, "full", 96)
    wrist = render_camera(path, variant, demos, "wrist", 64)
    assert full.shape == (96, 96, 3) and wrist.shape == (64, 64, 3) and full.dtype == np.uint8
    red = lambda picture: (picture[..., 0] > 150) & (picture[..., 1] < 90)  # the current point's marker
    rows, cols = np.nonzero(red(wrist))
    assert abs(rows.mean() - 31.5) < 2 and abs(cols.mean() - 31.5) < 2
    assert red(full).any() and not np.array_equal(full, render_camera(demos[0, :50], variant, demos, "full", 96))
    assert render_camera(path, variant, demos, "full", 224).shape == (224, 224, 3)


def test_bad_cameras_are_named():
    with pytest.raises(ValueError, match="distinct cameras among"):
        check_camera_names(["full", "top"], 96)
    with pytest.raises(ValueError, match="distinct cameras among"):
        check_camera_names(["wrist", "wrist"], 96)
    with pytest.raises(ValueError, match="`image_size` must be an integer of at least 8"):
        check_camera_names(["full"], 4)
    with pytest.raises(ValueError, match="Unknown camera 'top'"):
        render_camera(np.zeros((1, 2)), "euclidean", np.zeros((1, 2, 2)), "top", 32)
