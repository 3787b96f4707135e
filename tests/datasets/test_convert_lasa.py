"""Conversion of the LASA demonstrations to LeRobot datasets."""

import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_rfmp.datasets import convert_lasa as convert_module
from lerobot_rfmp.datasets.convert_lasa import convert_lasa, main
from lerobot_rfmp.lasa import VARIANTS, load_demonstrations, render_observation_image
from lerobot_rfmp.lasa.rendering import render_camera
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.feature_manifolds import commanded_feature, feature_manifold


@pytest.fixture(scope="module", params=VARIANTS)
def converted_sshape(request, tmp_path_factory):
    """(variant, root) of the Sshape converted on each variant; the euclidean root exists empty beforehand."""
    root = tmp_path_factory.mktemp("lasa") / f"sshape_{request.param}"
    if request.param == "euclidean":
        root.mkdir()
    assert convert_lasa("Sshape", request.param, root) == root
    return request.param, root


def test_dataset_contents(converted_sshape):
    variant, root = converted_sshape
    dataset = LeRobotDataset(f"local/lasa_sshape_{variant}", root=root)
    demos = load_demonstrations("Sshape", variant)
    dim = demos.dim
    assert dataset.meta.info.codebase_version == "v3.0"
    assert dataset.num_episodes == 7 and dataset.num_frames == 7 * 200
    assert dataset.fps == demos.fps
    assert dataset.meta.features["observation.state"]["names"] == (["x", "y"] if dim == 2 else ["x", "y", "z"])
    assert dataset.meta.features["observation.image"]["dtype"] == "image"
    assert feature_manifold(dataset.meta, "observation.state") == feature_manifold(dataset.meta, "action") == variant
    assert not list(root.parent.glob(".sshape*")), "the temporary directory is removed"
    # The action is the next state, and says so: a policy built from the dataset starts from the state.
    assert commanded_feature(dataset.meta) == "observation.state"
    config = RFMPConfig(device="cpu")
    config.resolve_manifold(dataset.meta)
    assert config.start_from_state is True

    columns = dataset.hf_dataset.with_format("numpy")
    states = np.stack(columns["observation.state"]).reshape(7, 200, dim)
    actions = np.stack(columns["action"]).reshape(7, 200, dim)
    assert states.dtype == actions.dtype == np.float32
    np.testing.assert_array_equal(states, demos.positions.astype(np.float32))
    np.testing.assert_array_equal(actions[:, :-1], states[:, 1:])
    np.testing.assert_array_equal(actions[:, -1], states[:, -1])
    if variant == "sphere":
        np.testing.assert_allclose(np.linalg.norm(states, axis=-1), 1.0, atol=1e-6)
        np.testing.assert_allclose(states[:, -1], np.broadcast_to(states[0, -1], (7, 3)), atol=1e-6)

    for index in (0, 1, 200 * 3 + 120):
        frame = dataset[index]
        episode, k = divmod(index, 200)
        assert frame["task"] == f"Draw the LASA Sshape on the {'plane' if variant == 'euclidean' else 'sphere'}"
        assert frame["observation.image"].shape == (3, 48, 48)
        image = (frame["observation.image"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        np.testing.assert_array_equal(
            image, render_observation_image(states[episode, : k + 1], variant, demos.positions)
        )


def test_help_lists_the_shapes(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "Sshape" in out and "Multi_L" in out and "--variant" in out


def test_unknown_shape_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--shape", "Circle", "--variant", "sphere", "--root", str(tmp_path / "out")])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err
    assert "invalid choice: 'Circle'" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="Unknown LASA shape"):
        convert_lasa("Circle", "sphere", tmp_path / "out")


def test_non_empty_root_is_a_clear_error(tmp_path, capsys):
    root = tmp_path / "out"
    root.mkdir()
    (root / "keep.txt").write_text("mine")
    with pytest.raises(SystemExit) as exit_info:
        main(["--shape", "Sshape", "--variant", "euclidean", "--root", str(root)])
    assert exit_info.value.code != 0
    assert "already exists" in capsys.readouterr().err
    assert [path.name for path in root.iterdir()] == ["keep.txt"]
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize(
    ("make_root", "message"),
    [
        (lambda tmp: (tmp / "file").write_text("x") and tmp / "file" / "out", "is a file, not a directory"),
        (lambda tmp: Path("/proc/lasa_out"), "Cannot write the dataset to /proc/lasa_out"),
    ],
)
def test_roots_that_cannot_be_written_are_clear_errors(tmp_path, capsys, make_root, message):
    root = make_root(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["--shape", "Sshape", "--variant", "euclidean", "--root", str(root), "--no-images"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_symlinked_root_receives_the_dataset(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    root = convert_lasa("Sshape", "euclidean", tmp_path / "link", images=False)
    assert root == target and (target / "meta" / "info.json").exists()
    assert (tmp_path / "link").is_symlink()


def test_failure_leaves_nothing_behind(tmp_path, monkeypatch):
    calls = 0

    def failing_render(*args):
        nonlocal calls
        calls += 1
        if calls > 250:  # after the first episode was saved
            raise RuntimeError("rendering failed")
        return render_observation_image(*args)

    monkeypatch.setattr(convert_module, "render_observation_image", failing_render)
    with pytest.raises(RuntimeError, match="rendering failed"):
        convert_lasa("Sshape", "sphere", tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_state_only_dataset_with_an_environment_state_copy(tmp_path):
    root = convert_lasa("Sshape", "euclidean", tmp_path / "ds", images=False, environment_state=True)
    dataset = LeRobotDataset("local/lasa_sshape_euclidean", root=root)
    assert "observation.image" not in dataset.features
    frame = dataset[10]
    np.testing.assert_array_equal(frame["observation.environment_state"].numpy(), frame["observation.state"].numpy())


def test_cameras_replace_the_picture_with_rgb_views_of_the_chosen_size(tmp_path):
    root = convert_lasa("Sshape", "euclidean", tmp_path / "cams", cameras=("full", "wrist"), image_size=16)
    dataset = LeRobotDataset("local/cams", root=root)
    assert "observation.image" not in dataset.meta.features
    assert tuple(dataset.meta.features["observation.images.wrist"]["shape"]) == (16, 16, 3)
    demos = load_demonstrations("Sshape", "euclidean").positions
    frame = dataset[210]  # episode 1, step 10
    expected = render_camera(demos[1, :11].astype(np.float32), "euclidean", demos, "wrist", 16)
    np.testing.assert_array_equal((frame["observation.images.wrist"] * 255).round().byte().permute(1, 2, 0), expected)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--cameras", "full", "--no-images"], "--cameras are pictures: leave out --no-images"),
        (["--cameras", "full", "--image-size", "2"], "`image_size` must be an integer of at least 8"),
        (["--cameras", "full", "full"], "distinct cameras among"),
    ],
)
def test_bad_camera_arguments_are_named_before_converting(tmp_path, capsys, arguments, message):
    with pytest.raises(SystemExit):
        main(["--shape", "Sshape", "--variant", "sphere", "--root", str(tmp_path / "out"), *arguments])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_lerobot_dataset_viz_saves_an_episode_of_a_converted_dataset(sshape_dataset, tmp_path):
    """What LeRobot's `lerobot-dataset-viz --mode local --save 1` runs (the `viz` extra): no display, offline."""
    from lerobot.scripts.lerobot_dataset_viz import visualize_dataset

    dataset = LeRobotDataset("local/lasa_sshape_sphere", root=sshape_dataset("sphere"))
    saved = visualize_dataset(dataset, episode_index=1, mode="local", save=True, output_dir=tmp_path)
    assert saved == tmp_path / "local_lasa_sshape_sphere_episode_1.rrd" and saved.stat().st_size > 0


def test_a_conversion_terminated_by_sigterm_leaves_nothing_behind(tmp_path, monkeypatch):
    calls = 0

    def terminated_render(*args):
        nonlocal calls
        calls += 1
        if calls == 250:  # after the first episode was saved, as `kill PID` would
            os.kill(os.getpid(), signal.SIGTERM)
        return render_observation_image(*args)

    monkeypatch.setattr(convert_module, "render_observation_image", terminated_render)
    with pytest.raises(SystemExit) as exit_info:
        convert_lasa("Sshape", "sphere", tmp_path / "out")
    assert exit_info.value.code == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


def test_the_staging_directory_of_a_killed_conversion_is_removed_by_the_next_one(tmp_path):
    finished = subprocess.Popen(["true"])  # its pid: a process that no longer runs, as after SIGKILL
    finished.wait()
    stale = tmp_path / f".out.staging-{finished.pid}-x1y2"
    running = tmp_path / f".out.staging-{os.getpid()}-a3b4"  # a conversion still at work: kept
    for staging in (stale, running):
        (staging / "dataset" / "meta").mkdir(parents=True)
    convert_lasa("Sshape", "euclidean", tmp_path / "out", images=False)
    assert sorted(tmp_path.iterdir()) == [running, tmp_path / "out"]
