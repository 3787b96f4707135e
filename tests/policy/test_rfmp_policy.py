"""RFMPConfig and RFMPPolicy in Python: config errors, the observation vector, the loss, sampling, save/load."""

import json
import sys

import pytest
import torch
from helpers.policy_inputs import DIMS, make_config, random_states, training_batch
from lerobot.configs import PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from safetensors.torch import load_file, save_file

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import MANIFOLD_BUFFER, RFMPPolicy
from lerobot_rfmp.policy.processor_rfmp import make_rfmp_pre_post_processors
from lerobot_rfmp.policy.vector_field import MLPVectorField


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"n_action_steps": 9, "horizon": 8}, "cannot exceed the prediction `horizon`"),
        ({"ode_solver": "heun"}, "`ode_solver` must be one of"),
        ({"manifold": "sphere", "ode_solver": "dopri5"}, "'dopri5' solver only integrates on Euclidean"),
        ({"manifold": "torus"}, "Unknown manifold 'torus'"),
        ({"context_window": 0}, "`context_window` must be >= 1"),
        ({"state_noise_std": float("nan")}, "`state_noise_std` must be a finite number. Got nan"),
        ({"sampling_temperature": float("inf")}, "`sampling_temperature` must be a finite number"),
        ({"manifold_atol": float("nan")}, "`manifold_atol` must be a finite number"),
        ({"optimizer_betas": (0.9, float("nan"))}, "`optimizer_betas` must be a finite number"),
        ({"optimizer_lr": 0.0}, "`optimizer_lr` must be > 0"),
        ({"image_encoder_stages": 5}, r"`image_encoder_stages` must be in \[1, 4\]"),
        ({"context_window": 50, "observation_stride": 3}, "must be a multiple of `observation_stride`"),
        ({"ema_decay": 1.0}, "`ema_decay` must be in"),
        ({"sampling_temperature": -0.1}, "`sampling_temperature` must be >= 0"),
    ],
)
def test_config_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RFMPConfig(**kwargs)


def test_sphere_features_are_not_normalized():
    mapping = RFMPConfig(manifold="sphere").normalization_mapping
    assert mapping["STATE"].value == "IDENTITY" and mapping["ACTION"].value == "IDENTITY"
    assert RFMPConfig().normalization_mapping["STATE"].value == "MIN_MAX"


def test_missing_features_are_named():
    config = make_config()
    config.input_features = {}
    with pytest.raises(ValueError, match="'observation.state'"):
        RFMPPolicy(config)
    config = make_config()
    config.output_features = {}
    with pytest.raises(ValueError, match="'action'"):
        RFMPPolicy(config)


def test_dimension_that_does_not_fit_the_manifold_is_named():
    with pytest.raises(ValueError, match="`action` of dimension 1 does not fit the manifold"):
        RFMPPolicy(make_config("sphere", state_dim=3, action_dim=1))


@pytest.mark.parametrize("manifold", ["euclidean", "sphere"])
def test_forward_gives_a_finite_loss_and_gradients_and_leaves_the_batch_alone(manifold):
    config = make_config(manifold)
    policy = RFMPPolicy(config)
    batch = training_batch(config)
    before = {k: v.clone() for k, v in batch.items()}
    loss, info = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss) and info["flow_matching_loss"] == loss.item()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in policy.model.parameters())
    assert all(p.grad is None for p in policy.ema_model.parameters())
    for key, value in before.items():
        torch.testing.assert_close(batch[key], value)


def test_padded_steps_past_the_episode_end_never_reach_the_loss_and_count_only_when_held():
    losses = {}
    for hold in (False, True):
        config = make_config(hold_final_action=hold, references_past_end=16 if hold else 0)
        torch.manual_seed(0)
        policy = RFMPPolicy(config)
        batch = training_batch(config)
        changed = {k: v.clone() for k, v in batch.items()}
        changed["action"][1, -5:] += 0.5
        torch.manual_seed(0)
        losses[hold] = policy.forward(batch)[0]
        torch.manual_seed(0)
        assert policy.forward(changed)[0] == losses[hold]
    assert losses[False] != losses[True]


def test_padded_history_is_never_used_as_context():
    config = make_config(context_window=20, references_per_sample=4)
    policy = RFMPPolicy(config)
    batch = training_batch(config)
    batch["observation.state_is_pad"][:] = False
    batch["observation.state_is_pad"][:, :10] = True
    changed = {k: v.clone() for k, v in batch.items()}
    changed["observation.state"][:, :10] = 100.0  # padded frames: must not reach the vector field
    torch.manual_seed(0)
    loss = policy.forward(batch)[0]
    torch.manual_seed(0)
    assert policy.forward(changed)[0] == loss


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("observation.state", float("nan"), "'observation.state' is not on the manifold 'sphere': it contains NaN"),
        ("observation.state", 2.0, "'observation.state' is not on the manifold 'sphere': its sphere part"),
        ("action", float("inf"), "'action' is not on the manifold 'sphere': it contains NaN or infinite"),
    ],
)
def test_bad_training_batches_are_named(key, value, message):
    config = make_config("sphere")
    batch = training_batch(config)
    batch[key][0, 3] = value
    with pytest.raises(ValueError, match=message):
        RFMPPolicy(config).forward(batch)


def test_batch_without_action_is_named():
    config = make_config()
    batch = training_batch(config)
    del batch["action"]
    with pytest.raises(ValueError, match="no 'action' feature"):
        RFMPPolicy(config).forward(batch)


def test_a_config_of_another_policy_type_is_refused_with_the_way_out():
    from lerobot.policies.act.configuration_act import ACTConfig

    with pytest.raises(TypeError, match=r"'act' policy.*get_policy_class\('act'\)"):
        RFMPPolicy(ACTConfig())


def test_bad_observations_at_inference_are_named():
    policy = RFMPPolicy(make_config("sphere"))
    with pytest.raises(ValueError, match="no 'observation.state'"):
        policy.select_action({"observation.image": torch.zeros(1, 3, 48, 48)})
    with pytest.raises(ValueError, match=r"must have shape \(batch, 3\)"):
        policy.select_action({"observation.state": torch.zeros(1, 2)})
    with pytest.raises(ValueError, match="off unit norm"):
        policy.select_action({"observation.state": torch.tensor([[0.0, 0.0, 0.5]])})


@pytest.mark.parametrize("manifold,solver", [("euclidean", "euler"), ("euclidean", "dopri5"), ("sphere", "rk4")])
def test_select_action_replans_every_n_action_steps(manifold, solver):
    config = make_config(manifold, ode_solver=solver, horizon=6, n_action_steps=3)
    policy = RFMPPolicy(config).eval()
    calls = []
    generate = policy.ema_model.generate_actions
    policy.ema_model.generate_actions = lambda *args, **kwargs: calls.append(1) or generate(*args, **kwargs)
    state = random_states(manifold, 2)
    for _ in range(7):
        action = policy.select_action({"observation.state": state})
        state = action
    assert action.shape == (2, DIMS[manifold]) and len(calls) == 3
    if manifold == "sphere":
        torch.testing.assert_close(action.norm(dim=-1), torch.ones(2), atol=1e-5, rtol=0)
    policy.reset()
    assert not policy.history and not policy._action_queue


def test_sphere_chunks_stay_on_the_sphere():
    policy = RFMPPolicy(make_config("sphere")).eval()
    chunk = policy.predict_action_chunk({"observation.state": random_states("sphere", 64)})
    assert chunk.shape == (64, policy.config.horizon, 3)
    assert (chunk.norm(dim=-1) - 1).abs().max() < 1e-5


@pytest.mark.parametrize("manifold", ["euclidean", "sphere"])
def test_sampling_temperature_sets_the_spread_of_the_chunks(manifold):
    state = random_states(manifold, 1).expand(256, -1)
    spreads = []
    for temperature in (1.0, 0.5, 0.0):
        policy = RFMPPolicy(make_config(manifold, sampling_temperature=temperature)).eval()
        torch.manual_seed(0)
        policy.load_state_dict(RFMPPolicy(make_config(manifold)).state_dict())
        spreads.append(policy.predict_action_chunk({"observation.state": state}).std(dim=0).max().item())
    # The same field from the same history: a colder base sample gives closer chunks, a deterministic one at 0.
    assert spreads[0] > spreads[1] > 0 and spreads[2] < 1e-6


def test_changing_batch_size_without_reset_is_an_error():
    policy = RFMPPolicy(make_config())
    policy.select_action({"observation.state": torch.zeros(2, 2)})
    with pytest.raises(ValueError, match="without reset"):
        policy.select_action({"observation.state": torch.zeros(3, 2)})


def test_ema_moves_towards_the_trained_weights_and_is_used_for_inference():
    # Without the smoothing the chunk is the sampler's own.
    policy = RFMPPolicy(make_config(ema_decay=0.999, smoothing_degree=None))
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.01)  # a small step: the policy refuses the infinite chunks that a step of 1 gives
    ema_before = [p.clone() for p in policy.ema_model.parameters()]
    policy.update()
    # The warm-up decay of the first update is 1/10, so the EMA moves 90 % of the way.
    for before, ema, trained in zip(ema_before, policy.ema_model.parameters(), policy.model.parameters(), strict=True):
        torch.testing.assert_close(ema, before + 0.9 * (trained - before))
    noise = torch.zeros(1, 2)
    obs = {"observation.state": torch.zeros(1, 2)}
    torch.manual_seed(0)
    expected = policy.ema_model.generate_actions(
        obs["observation.state"], obs["observation.state"], torch.zeros(1), noise
    )
    torch.testing.assert_close(policy.predict_action_chunk(obs, noise=noise), expected)


@pytest.mark.parametrize("manifold", ["euclidean", "sphere"])
def test_save_and_load_give_the_same_actions(manifold, tmp_path):
    policy = RFMPPolicy(make_config(manifold))
    policy.forward(training_batch(policy.config))[0].backward()
    policy.update()
    policy.save_pretrained(tmp_path)
    loaded = RFMPPolicy.from_pretrained(tmp_path)
    assert loaded.config.manifold == manifold
    states = random_states(manifold, 5, 12, generator=torch.Generator().manual_seed(1))
    for p in (policy, loaded):
        p.eval()
        p.reset()
    for k in range(12):
        obs = {"observation.state": states[:, k]}
        torch.manual_seed(k)
        a = policy.select_action(obs)
        torch.manual_seed(k)
        b = loaded.select_action(obs)
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_references_past_the_episode_end_train_the_policy_to_rest():
    config = make_config(references_past_end=4, references_per_sample=8, context_window=10)
    assert config.observation_delta_indices[-1] == 4 and config.action_delta_indices[0] == -3
    with pytest.raises(ValueError, match="references_past_end"):
        make_config(references_past_end=4, hold_final_action=False)
    # An episode ending 2 steps after the sampled frame: the references past it see the last frame and hold it.
    batch = {k: v[:1] for k, v in training_batch(config).items()}
    batch["observation.state_is_pad"][:] = False
    batch["observation.state_is_pad"][0, -2:] = True
    batch["action_is_pad"][:] = False
    batch["action_is_pad"][0, -(2 + config.horizon - 1) :] = True
    changed = {k: v.clone() for k, v in batch.items()}
    changed["observation.state"][0, -2:] = 50.0
    changed["action"][0, -(2 + config.horizon - 1) :] = 50.0
    policy = RFMPPolicy(config)
    torch.manual_seed(0)
    loss = policy.forward(batch)[0]
    torch.manual_seed(0)
    assert policy.forward(changed)[0] == loss


def test_state_noise_moves_states_along_the_manifold():
    policy = RFMPPolicy(make_config("sphere", state_noise_std=0.05))
    states = random_states("sphere", 1000)
    moved = policy.model.perturb_states(states)
    torch.testing.assert_close(moved.norm(dim=-1), torch.ones(1000))
    angle = policy.model.action_space.manifold.dist(states, moved)
    assert 0.04 < angle.mean() < 0.09


def test_the_sampler_s_conditioned_field_equals_the_training_forward():
    torch.manual_seed(0)
    field = MLPVectorField(state_dim=16, condition_dim=9, hidden_dim=32, num_layers=5)
    for parameter in field.parameters():  # move every weight and time bias
        parameter.data.normal_(0, 0.3)
    for i, activation in enumerate(field.activations):  # Swish slopes of either sign, one of them 0 (a / 2)
        activation.beta.data.uniform_(-2, 2)
        activation.beta.data[i] = 0.0
    x, condition = torch.randn(6, 16), torch.randn(6, 9)
    embedding = field.embed_condition(condition)
    conditioned = field.condition_on(condition, times=(0.0, 0.35))
    for index, t in enumerate((0.0, 0.35)):  # the prepared times, named by their index
        expected = field(x, torch.full((6, 1), t), embedding)
        torch.testing.assert_close(conditioned.at_grid(x, index), expected, atol=1e-5, rtol=1e-5)
    for t in (0.0, 0.35, 1.0):  # any time, computed on the call
        expected = field(x, torch.full((6, 1), t), embedding)
        torch.testing.assert_close(conditioned(x, t), expected, atol=1e-5, rtol=1e-5)


def test_the_sampler_s_folded_weights_follow_every_parameter_update():
    torch.manual_seed(0)
    field = MLPVectorField(state_dim=16, condition_dim=9, hidden_dim=32, num_layers=3)
    x, condition = torch.randn(2, 16), torch.randn(2, 9)

    def sampled_and_expected():
        with torch.no_grad():
            embedding = field.embed_condition(condition)
            sampled = field.condition_on(condition, times=(0.5,)).at_grid(x, 0)
            return sampled, field(x, torch.full((2, 1), 0.5), embedding)

    first, expected = sampled_and_expected()
    torch.testing.assert_close(first, expected, atol=1e-5, rtol=1e-5)
    with torch.no_grad():  # folded once, reused while nothing changes
        assert (
            field.condition_on(torch.zeros(2, 9), (0.5,)).folded is field.condition_on(torch.zeros(2, 9), (0.5,)).folded
        )
    optimizer = torch.optim.Adam(field.parameters(), lr=0.1)
    field(x, torch.full((2, 1), 0.5), field.embed_condition(condition)).square().sum().backward()
    optimizer.step()
    after_step, expected = sampled_and_expected()
    assert not torch.allclose(after_step, first)
    torch.testing.assert_close(after_step, expected, atol=1e-5, rtol=1e-5)
    field.load_state_dict(MLPVectorField(state_dim=16, condition_dim=9, hidden_dim=32, num_layers=3).state_dict())
    after_load, expected = sampled_and_expected()
    torch.testing.assert_close(after_load, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "as_input",
    [
        lambda state: state.double(),
        lambda state: state.half(),
        lambda state: state.numpy(),
        lambda state: state.double().numpy(),
        lambda state: state[0],  # one unbatched frame, as LeRobot's preprocessor would batch it
    ],
)
def test_inference_accepts_other_dtypes_numpy_and_a_single_frame(as_input):
    policy = RFMPPolicy(make_config("sphere")).eval()
    state = torch.nn.functional.normalize(torch.tensor([[0.3, 0.2, 1.0]]), dim=-1)
    torch.manual_seed(0)
    expected = policy.select_action({"observation.state": state})
    policy.reset()
    torch.manual_seed(0)
    action = policy.select_action({"observation.state": as_input(state)})
    assert action.dtype == torch.float32 and action.shape == (1, 3)
    torch.testing.assert_close(action, expected, atol=2e-3, rtol=0)  # float16 rounds the input


def test_integer_inputs_are_converted_and_unusable_ones_are_named():
    policy = RFMPPolicy(make_config("euclidean")).eval()
    assert policy.select_action({"observation.state": torch.tensor([[1, 0]])}).dtype == torch.float32
    with pytest.raises(ValueError, match="empty batch"):
        policy.select_action({"observation.state": torch.zeros(0, 2)})
    with pytest.raises(TypeError, match="must be a torch tensor or a NumPy array. Got list"):
        policy.select_action({"observation.state": [[0.0, 0.0]]})
    with pytest.raises(ValueError, match="real numbers"):
        policy.select_action({"observation.state": torch.zeros(1, 2, dtype=torch.bool)})


def test_sampling_settings_changed_after_loading_take_effect_and_structural_ones_are_refused(tmp_path):
    RFMPPolicy(make_config("euclidean")).save_pretrained(tmp_path)
    policy = RFMPPolicy.from_pretrained(tmp_path)
    frame = {"observation.state": torch.tensor([[0.2, -0.4]])}
    policy.config.sampling_temperature = 0.0  # deterministic from now on
    first = policy.predict_action_chunk(frame)
    policy.reset()
    torch.testing.assert_close(policy.predict_action_chunk(frame), first, rtol=0, atol=0)
    policy.config.ode_solver = "heun"
    for _ in range(2):  # refused at every replan, not only at the first after the change
        with pytest.raises(ValueError, match="`ode_solver` must be one of"):
            policy.predict_action_chunk(frame)
    policy.config.ode_solver = "euler"
    policy.config.horizon *= 2
    with pytest.raises(ValueError, match=r"\['horizon'\] of the policy's config changed after the policy was built"):
        policy.predict_action_chunk(frame)


# Bad input, second round: numbers that would reach the actions, checkpoints that do not fit their config.


def saved_checkpoint(directory, manifold="euclidean", **kwargs):
    """A trained-for-one-update policy saved with its processors, as `lerobot-train` saves a checkpoint."""
    config = make_config(manifold, **kwargs)
    dim = DIMS[manifold]
    stats = {
        key: {
            "min": -torch.ones(dim),
            "max": torch.ones(dim),
            "mean": torch.zeros(dim),
            "std": torch.ones(dim),
            "count": torch.tensor([200]),
        }
        for key in ("observation.state", "action")
    }
    policy = RFMPPolicy(config)
    policy.forward(training_batch(config))[0].backward()
    policy.update()
    policy.save_pretrained(directory)
    for processor in make_rfmp_pre_post_processors(config, stats):
        processor.save_pretrained(directory)
    return directory


def rewrite_weights(directory, change) -> None:
    tensors = load_file(directory / "model.safetensors")
    change(tensors)
    save_file(tensors, directory / "model.safetensors")


@pytest.mark.parametrize("manifold", ["euclidean", "sphere"])
def test_a_noise_argument_that_is_not_a_base_sample_is_refused(manifold):
    policy = RFMPPolicy(make_config(manifold))
    frame = {"observation.state": random_states(manifold, 1)}
    dim = DIMS[manifold]
    with pytest.raises(ValueError, match="'noise' is not on the manifold .*NaN or infinite"):
        policy.select_action(frame, noise=torch.full((1, dim), float("nan")))
    with pytest.raises(
        ValueError,
        match=rf"`noise` must be a tensor of shape \(1, {dim}\), a base sample per batch row. Got \(1, {dim + 1}\)",
    ):
        policy.predict_action_chunk(frame, noise=torch.zeros(1, dim + 1))
    if manifold == "sphere":
        with pytest.raises(ValueError, match="'noise' is not on the manifold 'sphere'.*off unit norm"):
            policy.predict_action_chunk(frame, noise=torch.zeros(1, dim))


@pytest.mark.parametrize("manifold", ["euclidean", "sphere"])
def test_a_chunk_that_is_not_finite_is_an_error_never_an_action(manifold):
    policy = RFMPPolicy(make_config(manifold))
    with torch.no_grad():
        policy.ema_model.vector_field.output.bias.fill_(float("nan"))
    frame = {"observation.state": random_states(manifold, 1)}
    message = f"The action chunk the policy computed is not on its manifold '{manifold}': it contains NaN"
    with pytest.raises(RuntimeError, match=message):
        policy.select_action(frame)
    with pytest.raises(RuntimeError, match="weights or normalization statistics with NaN"):
        policy.predict_action_chunk(frame)
    assert not policy._action_queue and policy.continuation.last_chunk is None


def test_non_finite_dataset_statistics_are_refused_when_the_policy_or_its_processors_are_made():
    config = make_config()
    stats = {
        key: {"min": torch.tensor([-1.0, -2.0]), "max": torch.tensor([1.0, 2.0])}
        for key in ("action", "observation.state")
    }
    stats["action"]["max"] = torch.tensor([1.0, float("inf")])
    with pytest.raises(ValueError, match=r"'action' 'max' of the dataset's statistics \(meta/stats.json\) holds NaN"):
        make_rfmp_pre_post_processors(config, stats)
    with pytest.raises(ValueError, match=r"'action' 'max' of the dataset's statistics \(meta/stats.json\) holds NaN"):
        RFMPPolicy(config, dataset_stats=stats)  # as LeRobot's factory builds it, also to fine-tune a checkpoint


def test_loading_refuses_weights_with_nan_and_missing_or_unexpected_tensors(tmp_path):
    directory = saved_checkpoint(tmp_path)
    original = load_file(directory / "model.safetensors")
    rewrite_weights(directory, lambda t: t["ema_model.vector_field.output.weight"].fill_(float("nan")))
    with pytest.raises(
        ValueError, match=r"weights \['ema_model.vector_field.output.weight'\] of .*model.safetensors hold NaN"
    ):
        RFMPPolicy.from_pretrained(directory)
    save_file({k: v for k, v in original.items() if not k.startswith("ema_model.")}, directory / "model.safetensors")
    with pytest.raises(
        ValueError, match=r"model.safetensors does not hold .* missing \['ema_model.*more, unexpected none"
    ):
        RFMPPolicy.from_pretrained(directory)
    save_file({**original, "extra": torch.zeros(1)}, directory / "model.safetensors")
    with pytest.raises(ValueError, match=r"missing none, unexpected \['extra'\]"):
        RFMPPolicy.from_pretrained(directory)
    # A checkpoint saved before the weights recorded their manifold still loads, with the same weights.
    save_file({k: v for k, v in original.items() if k != MANIFOLD_BUFFER}, directory / "model.safetensors")
    loaded = RFMPPolicy.from_pretrained(directory)
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in original.items())


def test_loading_refuses_a_config_whose_manifold_or_horizon_is_not_the_weights(tmp_path):
    directory = saved_checkpoint(tmp_path, "sphere")
    config_file = directory / "config.json"
    saved = json.loads(config_file.read_text())
    config_file.write_text(json.dumps({**saved, "manifold": "euclidean"}))
    with pytest.raises(ValueError, match="trained on the manifold 'sphere:3', but the config says 'euclidean'"):
        RFMPPolicy.from_pretrained(directory)
    config_file.write_text(json.dumps({**saved, "horizon": 8, "n_action_steps": 1}))
    with pytest.raises(
        ValueError,
        match=r"has shape \(64, 56\); the policy its config.json describes has \(64, 32\).*horizon \(8, chunks of 8 x 3",
    ):
        RFMPPolicy.from_pretrained(directory)


def test_loading_names_a_truncated_weights_file_and_a_config_json_that_does_not_parse(tmp_path):
    directory = saved_checkpoint(tmp_path)
    weights = directory / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"model.safetensors cannot be read as a safetensors file .*truncated"):
        RFMPPolicy.from_pretrained(directory)
    (directory / "config.json").write_text('{"type": "rfmp", "horizon": ')
    with pytest.raises(ValueError, match=r"config.json is not a valid policy config"):
        RFMPPolicy.from_pretrained(directory)


def test_loading_refuses_non_finite_or_misfit_statistics_in_the_processor_files(tmp_path):
    directory = saved_checkpoint(tmp_path)
    (statistics,) = directory.glob("policy_postprocessor*.safetensors")
    tensors = load_file(statistics)
    save_file({**tensors, "action.max": torch.tensor([1.0, float("nan")])}, statistics)
    with pytest.raises(ValueError, match=rf"'action' 'max' of {statistics} holds NaN"):
        RFMPPolicy.from_pretrained(directory)
    save_file({**tensors, "action.max": torch.ones(3)}, statistics)
    with pytest.raises(ValueError, match=r"'action.max' in .* has shape \(3,\), but the config's 'action' has \(2,\)"):
        RFMPPolicy.from_pretrained(directory)


def test_a_checkpoint_used_with_features_of_other_shapes_says_so(tmp_path):
    # As `lerobot-eval` loads an R^2 checkpoint for the sphere environment: the action from the environment (3-D).
    directory = saved_checkpoint(tmp_path, start_from_state=True)
    config = PreTrainedConfig.from_pretrained(directory)
    config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
    with pytest.raises(
        ValueError, match=r"trained with 'action' of shape \(2,\) on the manifold 'euclidean'.*gives \(3,\)"
    ):
        RFMPPolicy.from_pretrained(directory, config=config)


def test_n_action_steps_changed_after_loading_is_checked_at_the_next_replan(tmp_path):
    policy = RFMPPolicy.from_pretrained(saved_checkpoint(tmp_path))
    frame = {"observation.state": torch.tensor([[0.2, -0.4]])}
    policy.config.n_action_steps = 0
    with pytest.raises(ValueError, match="`n_action_steps` must be >= 1. Got 0."):
        policy.select_action(frame)
    with pytest.raises(ValueError, match="`n_action_steps` must be >= 1. Got 0."):
        policy.reset()
    policy.config.n_action_steps = 4
    with pytest.raises(ValueError, match="`n_action_steps` changed from 1 to 4 within an episode: call reset"):
        policy.select_action(frame)
    policy.reset()
    policy.select_action(frame)
    assert len(policy._action_queue) == 3


def test_a_horizon_out_of_proportion_names_its_cost():
    with pytest.raises(ValueError, match=r"`horizon` 100000 is out of proportion: .* 9e\+07 \(343 MiB in float32\)"):
        RFMPPolicy(make_config(horizon=100000))


@pytest.mark.parametrize("steps", ["-5", "0"])
def test_lerobot_train_steps_below_one_are_refused_before_training(steps, monkeypatch):
    policy = RFMPPolicy(make_config())
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot-train", "--policy.type=rfmp", f"--steps={steps}"])
    with pytest.raises(ValueError, match=f"lerobot-train's `--steps` is {steps}: the RFMP policy would not be trained"):
        policy.get_optim_params()
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot-train", "--policy.type=rfmp", "--steps=1"])
    policy.get_optim_params()


def test_lerobot_train_steps_below_one_in_the_config_file_are_refused(monkeypatch, tmp_path):
    config_file = tmp_path / "train.json"
    config_file.write_text(json.dumps({"steps": 0, "policy": {"type": "rfmp"}}))
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot_train.py", f"--config_path={config_file}"])
    with pytest.raises(ValueError, match="lerobot-train's `--steps` is 0"):
        RFMPPolicy(make_config()).get_optim_params()
    # Another program's arguments are not LeRobot's.
    monkeypatch.setattr(sys, "argv", ["my_script.py", "--steps=0"])
    RFMPPolicy(make_config()).get_optim_params()
