"""Chunk continuation on the manifold: RTC's soft mask, geodesic blending, the smooth refit, and the policy's
real-time chunking interface as LeRobot's RTC engine calls it."""

import math

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.rollout.inference.rtc import supports_rtc_inference
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.geometry.chunk_continuation import blend_toward, prefix_weights, smooth_chunk
from lerobot_rfmp.geometry.manifolds import check_point_on_manifold, make_manifold
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

POSE = "euclidean:3,sphere:4,euclidean:1"
SPACES = [("euclidean", 2), ("sphere", 3), ("sphere", 4), (POSE, 8)]


def random_points(spec: str, dim: int, *shape: int, generator=None, dtype=torch.float64) -> torch.Tensor:
    manifold = make_manifold(spec, dim)
    return manifold.projx(torch.randn(*shape, dim, generator=generator, dtype=dtype))


def on_manifold(spec: str, x: torch.Tensor, atol: float = 1e-5) -> bool:
    return check_point_on_manifold(x, spec, atol)[0]


def test_prefix_weights_follow_rtc_s_soft_mask():
    w = prefix_weights(delay=2, overlap=6, length=8, schedule="linear")
    assert w[:2].tolist() == [1.0, 1.0] and w[6:].tolist() == [0.0, 0.0]
    assert w[2:6].tolist() == pytest.approx([4 / 5, 3 / 5, 2 / 5, 1 / 5])
    exp = prefix_weights(2, 6, 8, "exp")
    assert exp[2].item() == pytest.approx(0.8 * math.expm1(0.8) / math.expm1(1))
    assert torch.all(exp[2:6] < w[2:6]) and torch.all(torch.diff(exp) <= 0)
    assert prefix_weights(2, 6, 8, "ones").tolist() == [1.0] * 6 + [0.0] * 2
    assert prefix_weights(2, 6, 8, "zeros").tolist() == [1.0] * 2 + [0.0] * 6
    with pytest.raises(ValueError, match="prefix schedule must be one of"):
        prefix_weights(0, 4, 8, "cosine")


@pytest.mark.parametrize("spec,dim", SPACES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_blending_moves_along_the_geodesic_by_the_weight(spec, dim, seed):
    generator = torch.Generator().manual_seed(seed)
    manifold = make_manifold(spec, dim)
    x, y = random_points(spec, dim, 3, 5, generator=generator), random_points(spec, dim, 3, 5, generator=generator)
    weights = torch.tensor([1.0, 0.75, 0.5, 0.25, 0.0])
    blended = blend_toward(manifold, x, y, weights)
    assert on_manifold(spec, blended, 1e-10)
    assert torch.equal(blended[:, 0], y[:, 0]) and torch.equal(blended[:, -1], x[:, -1])
    # On the geodesic from x to y at the fraction w of the distance, per factor.
    for k in range(1, 4):
        w = weights[k].item()
        torch.testing.assert_close(manifold.dist(x[:, k], blended[:, k]), w * manifold.dist(x[:, k], y[:, k]))
        torch.testing.assert_close(manifold.dist(blended[:, k], y[:, k]), (1 - w) * manifold.dist(x[:, k], y[:, k]))


@pytest.mark.parametrize("spec,dim", SPACES)
@pytest.mark.parametrize("seed,jerk_weight", [(0, 0.0), (1, 0.0), (2, 1000.0)])
def test_smoothing_keeps_chunks_on_the_manifold_and_geodesics_as_they_are(spec, dim, seed, jerk_weight):
    generator = torch.Generator().manual_seed(seed)
    manifold = make_manifold(spec, dim)
    anchor = random_points(spec, dim, 2, generator=generator)
    velocity = manifold.proju(anchor, 0.05 * torch.randn(2, dim, generator=generator, dtype=torch.float64))
    steps = torch.arange(-2, 9, dtype=torch.float64)
    # A geodesic at constant speed through the anchor is linear in the log map at the anchor: a fit keeps it.
    geodesic = manifold.expmap(anchor[:, None], steps[None, :, None] * velocity[:, None])
    known, chunk = geodesic[:, :3], geodesic[:, 3:]
    weights = torch.full((3,), 100.0)
    smoothed = smooth_chunk(manifold, chunk, anchor, known, steps[:3], weights, 3, jerk_weight=jerk_weight)
    torch.testing.assert_close(smoothed, chunk, atol=1e-9, rtol=0)
    noisy = manifold.projx(chunk + 0.02 * torch.randn(chunk.shape, generator=generator, dtype=torch.float64))
    smoothed = smooth_chunk(manifold, noisy, anchor, known, steps[:3], weights, 3, jerk_weight=jerk_weight)
    assert on_manifold(spec, smoothed, 1e-10)
    # The fit is nearer the clean geodesic than the noisy chunk was.
    assert manifold.dist(smoothed, chunk).mean() < manifold.dist(noisy, chunk).mean()


def test_smoothing_on_euclidean_space_is_a_weighted_polynomial_fit():
    manifold = make_manifold("euclidean", 1)
    steps = torch.arange(1, 9, dtype=torch.float64)
    cubic = (0.3 - 0.2 * steps + 0.05 * steps**2 - 0.004 * steps**3)[None, :, None]
    anchor = torch.zeros(1, 1, dtype=torch.float64)
    nothing = torch.zeros(1, 0, 1, dtype=torch.float64)
    empty = torch.zeros(0, dtype=torch.float64)
    torch.testing.assert_close(smooth_chunk(manifold, cubic, anchor, nothing, empty, empty, degree=3), cubic)
    line = smooth_chunk(manifold, cubic, anchor, nothing, empty, empty, degree=1)
    assert torch.all(torch.diff(line[0, :, 0], n=2).abs() < 1e-12)
    # A known point of large weight is passed through; more degrees than points are capped.
    known = torch.full((1, 1, 1), 2.0, dtype=torch.float64)
    short = smooth_chunk(manifold, cubic[:, :2], anchor, known, torch.zeros(1), torch.full((1,), 1e8), degree=5)
    torch.testing.assert_close(short, cubic[:, :2], atol=1e-6, rtol=0)


def test_the_jerk_weight_smooths_the_switch_from_the_executed_motion():
    """On R^1: executed actions at steps -2..0 on a parabola, a chunk that turns away from it. The jerk penalty
    lowers the squared third differences of the executed-then-fitted motion, more with a larger weight, and the
    fit still follows the chunk (it is not the parabola's extrapolation)."""
    manifold = make_manifold("euclidean", 1)
    steps = torch.arange(-2, 9, dtype=torch.float64)
    parabola = 0.01 * steps**2
    known = parabola[None, :3, None]
    chunk = (parabola[3:] - 0.02 * torch.arange(1, 9, dtype=torch.float64) ** 2)[None, :, None]
    anchor, weights = known[:, -1], torch.full((3,), 100.0)

    def jerk(jerk_weight: float) -> tuple[float, torch.Tensor]:
        fitted = smooth_chunk(manifold, chunk, anchor, known, steps[:3], weights, 5, jerk_weight=jerk_weight)
        motion = torch.cat([known, fitted], dim=1)[0, :, 0]
        return torch.diff(motion, n=3).square().sum().item(), fitted

    (plain, _), (some, _), (much, much_fit) = jerk(0.0), jerk(100.0), jerk(1e4)
    assert much < some < plain
    extrapolated = parabola[3:][None, :, None]
    assert (much_fit - chunk).abs().max() < (extrapolated - chunk).abs().max()


def config_on(spec: str, dim: int, **kwargs) -> RFMPConfig:
    return RFMPConfig(
        manifold=spec,
        device="cpu",
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (dim,))},
        **{"references_per_sample": 4, "context_window": 8, "references_past_end": 2, **kwargs},
    )


def observation(spec: str, dim: int, batch: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return {OBS_STATE: random_points(spec, dim, batch, generator=generator, dtype=torch.float32)}


def test_lerobot_s_rtc_engine_accepts_rfmp():
    assert supports_rtc_inference(RFMPPolicy(config_on("sphere", 3)))


@pytest.mark.parametrize("spec,dim", SPACES)
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_continued_chunk_follows_the_left_over_over_the_delay_and_stays_on_the_manifold(spec, dim, delay):
    policy = RFMPPolicy(config_on(spec, dim)).eval()
    left_over = random_points(spec, dim, 2, 5, generator=torch.Generator().manual_seed(3), dtype=torch.float32)
    chunk = policy.predict_action_chunk(observation(spec, dim), inference_delay=delay, prev_chunk_left_over=left_over)
    assert chunk.shape == (2, policy.config.horizon, dim)
    # Row i of the left-over is planned for row i of the new chunk (LeRobot's contract): the executed rows 0 .. delay - 1.
    assert torch.equal(chunk[:, :delay], left_over[:, :delay])
    assert on_manifold(spec, chunk)
    # LeRobot's engine passes one unbatched left-over, zero-padded to its execution horizon.
    policy.reset()
    padded = torch.cat([left_over[0], torch.zeros(4, dim)])
    chunk = policy.predict_action_chunk(observation(spec, dim, 1), inference_delay=delay, prev_chunk_left_over=padded)
    assert torch.equal(chunk[0, :delay], left_over[0, :delay]) and on_manifold(spec, chunk)


@pytest.mark.parametrize(
    "delay,rows,penalized",
    [(2, 7, True), (3, 4, True), (4, 7, True), (4, 5, True), (7, 9, True), (4, 4, False), (5, 3, False)],
)
def test_under_rtc_the_refit_drops_the_jerk_penalty_only_where_a_long_delay_covers_the_left_over(
    delay, rows, penalized
):
    """Up to a delay of smoothing_past_steps, and beyond it while left-over rows remain after the delay, the penalty
    smooths the switch; where a longer delay covers the whole left-over the refit continues
    `ContinuationSettings.long_delay_past_steps` rows of the old plan without it (with it the motion diverged)."""
    generator = torch.Generator().manual_seed(3)
    left_over = random_points("euclidean", 2, 1, rows, generator=generator, dtype=torch.float32)
    chunks = []
    for jerk_weight in (0.0, 300.0):
        torch.manual_seed(0)
        policy = RFMPPolicy(config_on("euclidean", 2, smoothing_past_steps=3, smoothing_jerk_weight=jerk_weight))
        torch.manual_seed(1)
        batch = observation("euclidean", 2, 1)
        chunks.append(policy.eval().predict_action_chunk(batch, inference_delay=delay, prev_chunk_left_over=left_over))
    executed = min(delay, rows)  # the rows executed during inference
    assert torch.equal(chunks[0][:, :executed], chunks[1][:, :executed])
    assert torch.allclose(chunks[0], chunks[1]) != penalized


def test_the_soft_mask_pulls_the_new_chunk_toward_the_left_over():
    """With the smoothing off, rows move toward the left-over by the schedule: all of it with "ones", none of it
    beyond the delay with "zeros"."""
    config = config_on("sphere", 3, smoothing_degree=None)
    policy = RFMPPolicy(config).eval()
    left_over = random_points("sphere", 3, 1, 4, generator=torch.Generator().manual_seed(5), dtype=torch.float32)

    def chunk(schedule: str) -> torch.Tensor:
        config.continuation_schedule = schedule
        policy.reset()
        torch.manual_seed(0)
        return policy.predict_action_chunk(observation("sphere", 3, 1), prev_chunk_left_over=left_over)

    free, followed, blended = chunk("zeros"), chunk("ones"), chunk("linear")
    torch.testing.assert_close(followed[:, :4], left_over)
    torch.testing.assert_close(followed[:, 4:], free[:, 4:])
    manifold = make_manifold("sphere", 3)
    fractions = manifold.dist(free[:, :4], blended[:, :4]) / manifold.dist(free[:, :4], left_over)
    # The linear mask over the 4 rows the left-over is aligned with, row i with the left-over's row i.
    torch.testing.assert_close(fractions[0], torch.tensor([4 / 5, 3 / 5, 2 / 5, 1 / 5]), atol=1e-4, rtol=0)


def test_select_action_continues_the_executed_motion_on_the_manifold():
    policy = RFMPPolicy(config_on(POSE, 8)).eval()
    actions = []
    batch = observation(POSE, 8, 3)
    for _ in range(3 * policy.config.n_action_steps):
        actions.append(policy.select_action(batch))
    actions = torch.stack(actions, dim=1)
    assert on_manifold(POSE, actions)
    assert len(policy.continuation.executed) == policy.config.smoothing_past_steps


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"prev_chunk_left_over": torch.zeros(4, 2)}, r"must have shape \(steps, 3\) or \(2, steps, 3\)"),
        ({"prev_chunk_left_over": torch.zeros(3, 4, 3)}, r"must have shape .* Got \(3, 4, 3\)"),
        (
            {"prev_chunk_left_over": torch.tensor([[0.0, 0.0, 2.0]])},
            "'prev_chunk_left_over' is not on the manifold 'sphere': its sphere part",
        ),
        (
            {"prev_chunk_left_over": torch.tensor([[0.0, 0.0, 1.0], [float("nan"), 0.0, 1.0], [0.0, 0.0, 0.0]])},
            "'prev_chunk_left_over' is not on the manifold 'sphere': it contains NaN",
        ),
        ({"state": float("inf")}, "'observation.state' is not on the manifold 'sphere': it contains NaN or infinite"),
        ({"state": 1.01}, "'observation.state' is not on the manifold 'sphere': its sphere part"),
        ({"inference_delay": 17, "prev_chunk_left_over": torch.eye(3)}, "from 0 to the chunk's horizon 16"),
        ({"inference_delay": -1}, "from 0 to the chunk's horizon 16: .* Got -1"),
        ({"inference_delay": 1.5}, "must be an integer"),
    ],
)
@pytest.mark.parametrize("compiled", [False, True])  # the compiled checks refuse what the tensor checks refuse
def test_bad_real_time_chunking_input_is_refused(kwargs, message, compiled):
    policy = RFMPPolicy(config_on("sphere", 3, compiled_sampler=compiled)).eval()
    batch, kwargs = observation("sphere", 3), dict(kwargs)
    if "state" in kwargs:
        batch[OBS_STATE][1] *= kwargs.pop("state")
    with pytest.raises(ValueError, match=message):
        policy.predict_action_chunk(batch, **kwargs)


@pytest.mark.parametrize("spec,dim", SPACES)
def test_the_compiled_checks_trim_a_padded_left_over_as_the_tensor_checks_do(spec, dim):
    chunks = {}
    for compiled in (False, True):
        torch.manual_seed(0)
        policy = RFMPPolicy(config_on(spec, dim, compiled_sampler=compiled)).eval()
        left_over = policy.predict_action_chunk(observation(spec, dim))[:, 4:10]
        padded = torch.cat([left_over, torch.zeros(2, 3, dim)], dim=1)  # LeRobot pads to the execution horizon
        batch = observation(spec, dim, seed=1)
        chunks[compiled] = policy.predict_action_chunk(batch, inference_delay=2, prev_chunk_left_over=padded)
        assert policy.checks.left_over(padded, 2, 2).shape == left_over.shape
    torch.testing.assert_close(chunks[True], chunks[False], atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"continuation_schedule": "cosine"}, "`continuation_schedule` must be one of"),
        ({"smoothing_degree": 0}, "`smoothing_degree` must be >= 1"),
        ({"smoothing_past_weight": 0.0}, "`smoothing_past_weight` must be > 0"),
        ({"smoothing_past_steps": -1}, "`smoothing_past_steps` must be >= 0"),
        ({"smoothing_jerk_weight": -1.0}, "`smoothing_jerk_weight` must be >= 0"),
    ],
)
def test_bad_continuation_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        config_on("sphere", 3, **kwargs)


def test_real_time_chunking_counts_the_steps_executed_between_chunks():
    """LeRobot's RTC engine calls the policy once per replan: the kept observations are numbered by the steps
    executed in between (the rows of the last chunk no longer left over), so the context gaps stay in frames."""
    policy = RFMPPolicy(config_on("sphere", 3)).eval()
    chunk = policy.predict_action_chunk(observation("sphere", 3, 1))
    chunk = policy.predict_action_chunk(observation("sphere", 3, 1, seed=1), prev_chunk_left_over=chunk[0, 3:])
    # Rows 0-2 are gone; row 3 is planned for the observation's step: 3 steps after the first observation.
    assert list(policy.history.frames) == [0, 3]
    # Nothing executed since: the same frame, observed again, replaces the kept one.
    policy.predict_action_chunk(observation("sphere", 3, 1, seed=2), prev_chunk_left_over=chunk[0])
    assert list(policy.history.frames) == [0, 3] and len(policy.history) == 2


@pytest.mark.parametrize("spec,dim", SPACES)
def test_real_time_chunking_continues_the_actions_sent_from_the_last_chunk(spec, dim):
    """Under RTC the left-over's rows executed during inference (from row 0, the observation's own step) are kept,
    and the refit continues the last chunk's rows sent before them, as `select_action` fits on from what it sent."""
    policy = RFMPPolicy(config_on(spec, dim, smoothing_jerk_weight=100.0)).eval()
    first = policy.predict_action_chunk(observation(spec, dim, 2))
    second = policy.predict_action_chunk(
        observation(spec, dim, 2, seed=1), inference_delay=2, prev_chunk_left_over=first[:, 2:]
    )
    torch.testing.assert_close(second[:, :2], first[:, 2:4], atol=0, rtol=0)
    assert on_manifold(spec, second)
    # A left-over that is not the end of the policy's last chunk: its executed rows are kept all the same.
    policy.reset()
    other = random_points(spec, dim, 2, 5, generator=torch.Generator().manual_seed(3), dtype=torch.float32)
    torch.manual_seed(0)
    chunk = policy.predict_action_chunk(observation(spec, dim, 2), inference_delay=2, prev_chunk_left_over=other)
    assert torch.equal(chunk[:, :2], other[:, :2]) and not torch.equal(chunk[:, 2], other[:, 2])


@pytest.mark.parametrize("spec,dim", SPACES)
def test_start_from_state_begins_the_motion_where_the_state_is(spec, dim):
    """The first chunk of an episode continues from the observed state: its first action is nearer the state than
    the same draw's first action without it (the field is untrained: its chunk starts anywhere)."""
    manifold = make_manifold(spec, dim)
    batch = observation(spec, dim, 3)

    def first_action(start_from_state: bool) -> torch.Tensor:
        policy = RFMPPolicy(config_on(spec, dim, start_from_state=start_from_state, smoothing_jerk_weight=1e3))
        policy.eval()
        torch.manual_seed(0)
        return policy.select_action(batch)

    free, started = first_action(False), first_action(True)
    assert on_manifold(spec, started)
    state = batch[OBS_STATE]
    assert torch.all(manifold.dist(started, state) < manifold.dist(free, state))


def test_start_from_state_needs_a_state_shaped_like_the_action():
    with pytest.raises(ValueError, match="`start_from_state` takes the observed state .* shape \\(3,\\). Got \\(4,\\)"):
        RFMPConfig(
            manifold="euclidean",
            device="cpu",
            start_from_state=True,
            input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (4,))},
            output_features={ACTION: PolicyFeature(FeatureType.ACTION, (3,))},
        ).validate_features()


def test_start_from_state_needs_the_state_and_the_action_normalized_alike():
    from lerobot_rfmp.policy.processor_rfmp import make_rfmp_pre_post_processors

    config = config_on("euclidean", 2, start_from_state=True)
    stats = {key: {"min": torch.zeros(2), "max": torch.ones(2)} for key in (OBS_STATE, ACTION)}
    # Where the action is the next state, the statistics differ by the first frames: a little is accepted.
    stats[ACTION] = {"min": torch.tensor([0.005, 0.0]), "max": torch.ones(2)}
    make_rfmp_pre_post_processors(config, stats)
    stats[ACTION] = {"min": torch.zeros(2), "max": torch.tensor([1.0, 2.0])}
    with pytest.raises(ValueError, match=r"same normalization statistics \(within 1% .*their 'max' differ"):
        make_rfmp_pre_post_processors(config, stats)


def test_start_from_state_without_a_state_in_the_observation_says_what_to_do():
    policy = RFMPPolicy(config_on("euclidean", 2, start_from_state=True)).eval()
    with pytest.raises(ValueError, match="`start_from_state` continues the first chunk from 'observation.state'"):
        policy._start_of_motion({"observation.image": torch.zeros(1, 3, 8, 8)})


@pytest.mark.parametrize("use_state,images,expected", [(True, False, True), (True, True, True), (False, True, False)])
def test_start_from_state_follows_the_dataset_for_policies_that_see_the_state(use_state, images, expected):
    """A dataset whose action commands the state turns it on, except for an image-only policy (it runs from pixels)."""
    vector = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    features = {OBS_STATE: vector, ACTION: {**vector, "info": {"commands": OBS_STATE}}}
    inputs = {OBS_STATE: PolicyFeature(FeatureType.STATE, (2,))}
    if images:
        inputs["observation.image"] = PolicyFeature(FeatureType.VISUAL, (3, 48, 48))
    config = RFMPConfig(
        device="cpu",
        use_state=use_state,
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (2,))},
    )
    config.resolve_manifold(features)
    assert config.start_from_state is expected
