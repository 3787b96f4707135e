"""Configuration of the Riemannian Flow Matching Policy (Braun et al., IROS 2024)."""

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.geometry.action_space import FLOW_TYPES
from lerobot_rfmp.geometry.base_distributions import SPHERE_BASE_DISTRIBUTIONS
from lerobot_rfmp.geometry.chunk_continuation import PREFIX_SCHEDULES
from lerobot_rfmp.geometry.manifolds import (
    factor_slices,
    has_sphere_factor,
    is_euclidean,
    is_product,
    parse_manifold_spec,
)
from lerobot_rfmp.geometry.ode_solvers import check_solver
from lerobot_rfmp.policy.compiled_sampler import check_compiled_sampler_available
from lerobot_rfmp.policy.feature_manifolds import commanded_feature, feature_manifold
from lerobot_rfmp.policy.training_recipe import IMAGE_FIELDS, WINDOW_FIELDS, choose_recipe, command_line_image_shapes
from lerobot_rfmp.policy.validation import (
    AT_LEAST_ONE,
    NON_NEGATIVE,
    POSITIVE,
    Interval,
    check_numeric_settings,
    config_errors_logged,
    dataclass_settings,
)

_LOGGER = logging.getLogger(__name__)

MAX_TRAINING_CHUNK_VALUES = 2**22
"""The most action values one loaded training sample may expand to: `references_per_sample` x
`samples_per_reference` chunks of `horizon` x action dimension values (16 MiB in float32, before the batch size and
the activations and gradients of the vector field, whose first and last layers have horizon x action dimension x
`hidden_dim` weights each)."""

# How each chunk continues the motion executed before it (`chunk_continuation.ContinuationSettings`).
CONTINUATION_SETTINGS = (
    "episode_base_sample",
    "continuation_schedule",
    "smoothing_degree",
    "smoothing_past_steps",
    "smoothing_past_weight",
    "smoothing_jerk_weight",
    "start_from_state",
)
# The fields a built policy reads at every replan, so they may change after it is built; the others are fixed then.
SAMPLING_SETTINGS = (
    "sampling_temperature",
    "ode_solver",
    "ode_steps",
    "ode_atol",
    "ode_rtol",
    "srfmp_integration_time",
    "compiled_sampler",
    "manifold_atol",
    *CONTINUATION_SETTINGS,
)

TRAINING_RECIPES = (None, "state", "visuomotor", "custom")
IMAGE_ENCODER_DTYPES = (None, "float32", "bfloat16", "auto")

# The valid values of RFMPConfig's numeric fields; every other number only has to be finite.
SETTING_INTERVALS = {
    **dict.fromkeys(
        (
            "horizon",
            "n_action_steps",
            "context_window",
            "references_per_sample",
            "samples_per_reference",
            "observation_stride",
            "image_feature_dim",
            "spatial_softmax_num_keypoints",
            "hidden_dim",
            "ode_steps",
            "smoothing_degree",
        ),
        AT_LEAST_ONE,
    ),
    "num_layers": Interval(2),  # an input and an output layer
    "resize_shape": AT_LEAST_ONE,
    "crop_ratio": Interval(0, 1, low_included=False),
    "image_encoder_stages": Interval(1, 4),  # ResNet-18's four stages
    **dict.fromkeys(
        (
            "references_past_end",
            "state_noise_std",
            "sampling_temperature",
            "smoothing_past_steps",
            "smoothing_jerk_weight",
        ),
        NON_NEGATIVE,
    ),
    **dict.fromkeys(
        (
            "euclidean_base_sigma",
            "sphere_base_sigma",
            "srfmp_position_gain",
            "srfmp_time_gain",
            "srfmp_integration_time",
            "ode_atol",
            "ode_rtol",
            "manifold_atol",
            "smoothing_past_weight",
            "optimizer_lr",
        ),
        POSITIVE,
    ),
    "ema_decay": Interval(0, 1, high_included=False),
    "srfmp_initial_time_share": Interval(0, 1, high_included=False),
    "optimizer_betas": Interval(0, 1, high_included=False),
    "optimizer_eps": POSITIVE,
    "optimizer_weight_decay": NON_NEGATIVE,
}


@PreTrainedConfig.register_subclass("rfmp")
@dataclass
class RFMPConfig(PreTrainedConfig):
    """Configuration class for RFMPPolicy.

    RFMP learns a vector field on the manifold of action chunks by conditional flow matching along geodesics,
    conditioned on the observation vector o = [o_ref, o_ctx, gap]: the latest observation, a context observation
    drawn uniformly from the last `context_window` ones, and their distance in steps. At inference it integrates the
    field from a base sample (t = 0) to an action chunk (t = 1) and executes the first `n_action_steps` actions.

    Notes on the inputs and outputs:
        - "action" is required and lives on `manifold`; so does "observation.state" when the policy uses it.
        - Either "observation.state" or at least one image feature ("observation.image...", (3, H, W)) is
          required. Each image is encoded by a ResNet-18 trained end-to-end (visuomotor RFMP); the state is added
          to the image features when the dataset has it and `use_state` is set.
        - Euclidean features are min-max normalized to [-1, 1]; sphere features are not normalized, since scaling
          each dimension would take them off the sphere. On a product with sphere factors (a pose
          [x, y, z, qw, qx, qy, qz, gripper] on "euclidean:3,sphere:4,euclidean:1") RFMP's own processor step
          normalizes each Euclidean factor and leaves the sphere factors as they are (`processor_rfmp`).

    Args:
        manifold: The manifold of the state and action features: "euclidean", "sphere" (unit vectors of the
            feature's dimension), or a product such as "euclidean:3,sphere:4,euclidean:1". None (the default)
            takes the manifold the dataset declares for "action" (and "observation.state", which must agree) in
            its metadata (`lerobot_rfmp.policy.feature_manifolds`) when the policy is built from the dataset,
            as `lerobot-train` does; a dataset that declares none, or no dataset at all (a config built in Python,
            a policy built from an environment's features), gives "euclidean". A manifold given here must agree
            with the dataset's declaration: a mismatch is an error naming both. A saved policy keeps its
            manifold.
        factor_normalization_mapping: The normalization of the Euclidean factors of a product manifold with
            sphere factors, by feature type ("STATE", "ACTION"). None (the default) takes the modes of
            `normalization_mapping` when the manifold is known, and `normalization_mapping` then holds IDENTITY
            for those types: LeRobot's normalizer leaves such features whole to RFMP's per-factor step.
        horizon: Number of actions in a predicted chunk (T_a in the paper, 8 in its experiments). With the chunk
            continuation 16 measures better than 8 on the LASA positions, orientations and poses at the default
            temperature: smoother, closer to the demonstrations, and a longer left-over for real-time chunking
            (docs/smooth-motions.md as of commit f2accf4).
        n_action_steps: Number of actions of each chunk executed before replanning (T_e in the paper, which uses
            half the horizon). 1 replans at every step: with the chunk continuation each new chunk goes on from the
            executed motion and blends toward the previous plan, so replanning more often corrects sooner without
            the jumps it makes as sampled (docs/smooth-motions.md; its horizon and cadence tables as of commit f2accf4).
        context_window: The context observation is drawn from the last `context_window` observations before the
            reference one (the gap is 1 to `context_window` steps). A window at least as long as the episodes is
            the paper's "full history".
        references_per_sample: Reference frames used from each loaded window, `observation_stride` frames apart.
            Each one trains on its own action chunk, so one loaded sample yields this many chunks. None (the
            default) takes the training recipe's (`training_recipe`).
        samples_per_reference: Draws of (flow time, base sample, context frame) per reference frame. None: the
            training recipe's.
        observation_stride: Frames between consecutive observations of a training window: references and context
            frames lie on this grid, and so do the context gaps at inference. Above 1 a window covers the same span
            with fewer observations, which is what makes visuomotor training affordable (each observation is one
            decoded and encoded image); `context_window` must be a multiple of it. None: the training recipe's.
        hold_final_action: Past the end of an episode, train the chunk to hold the last action (the demonstration
            has come to rest, so the policy learns to stay at the goal). When False, those padded steps are masked
            out of the loss.
        references_past_end: Reference frames reach up to this many steps past the end of an episode, where the
            demonstration rests at its last frame (needs `hold_final_action`). They teach the policy to stay at
            the goal once it is there.
        state_noise_std: Standard deviation of the noise added to the reference and context states in training
            (normalized units; along the manifold), so that the policy learns to steer back to the
            demonstrations from nearby states.
        use_state: Condition on "observation.state" besides the images when the dataset has it (a policy without
            images always uses the state).
        image_feature_dim: Size of the features of one image (a linear layer after the keypoints).
        spatial_softmax_num_keypoints: Number of spatial-softmax keypoints of the image encoder.
        image_encoder_stages: Residual stages of ResNet-18 kept in the image encoder, 1 to 4. 4 is the full trunk of
            the paper and of Diffusion Policy; on small frames its last stages see maps of 2 to 4 pixels, and a trunk
            cut after stage 2 or 1 keeps the keypoints' resolution at a fraction of the cost. None: the training
            recipe's.
        resize_shape: (height, width) every camera's frames are resized to before the encoder; None: the training
            recipe's (where a config sets every window field itself, None keeps the frames' own size).
        crop_ratio: The crop's share of the (resized) frame's height and width, in (0, 1]: a random crop in training
            (with `crop_is_random`), the centre crop at inference, as Diffusion Policy's `crop_ratio`; 1 crops
            nothing. None: the training recipe's (where a config sets every window field itself, no crop).
        crop_is_random: Crop at a random place in training (always at the centre at inference).
        image_encoder_dtype: The precision of the image encoder's trunk: "float32", "bfloat16", or "auto":
            bfloat16 where the device computes it (a CPU with AVX512-BF16 or AMX, a CUDA device with bfloat16
            support), float32 elsewhere, decided on the machine that runs the policy. The keypoints, the vector field
            and the solve stay in float32. None: the training recipe's (where a config sets every window field
            itself, float32). LeRobot's `use_amp` still puts the whole forward pass under its autocast.
        use_separate_rgb_encoder_per_camera: One image encoder per camera instead of one shared by all cameras.
        training_recipe: Which default recipe filled the fields left at None (`lerobot_rfmp.policy.training_recipe`),
            chosen from the inputs when the training window is first needed: "state" (long windows of consecutive
            frames) or "visuomotor" (a few observations per window, sized by the number of cameras and their
            resolution, with resized and cropped frames); "custom" where the config sets every window field itself.
            Set by the policy and saved with it; the training log says what was chosen and why.
        in_memory_windows: Gather the training windows from the dataset's state and action held in memory as
            normalized tensors (`lerobot_rfmp.policy.in_memory_windows`), LeRobot's loader delivering only the
            sampled frames, instead of letting the loader build each window frame by frame: the same windows and
            `*_is_pad` masks for the same sampled frames, at a fraction of the loader's cost. For datasets without
            images only. None (the default) gathers them in memory where `lerobot-train`'s dataset is found on this
            machine and has no images (`training_recipe.command_line_image_shapes`), and leaves them to the loader
            otherwise; not saved as resolved, so a checkpoint decides again where it is trained further.
        pretrained_backbone_weights: Path of a local torchvision ResNet-18 state dict to start the image encoder
            from; None starts from random weights (nothing is downloaded).
        hidden_dim: Width of the MLP vector field.
        num_layers: Number of linear layers of the MLP vector field.
        euclidean_base_sigma: Standard deviation of the Gaussian base distribution on Euclidean factors (in
            normalized units).
        sphere_base_sigma: Standard deviation of the wrapped Gaussian base distribution at the pole
            (0, ..., 0, 1) on sphere factors.
        sphere_base_distribution: The base distribution on sphere factors: "wrapped_gaussian" (the default, RFMP's)
            or "uniform" on the whole sphere, which the SRFMP paper (arXiv 2412.10855, Table VI) found better on the
            sphere. `sampling_temperature` below 1 moves uniform base points toward the pole along their geodesics.
        flow_type: "rfmp" (the default: the geodesic path, integrated from t = 0 to 1) or "srfmp", Stable RFMP
            (Ding et al., IEEE T-RO 2025, arXiv 2412.10855; `lerobot_rfmp.geometry.stable_flow`): the flow's state
            gets a pseudo-time tau with dynamics d tau / dt = srfmp_time_gain (1 - tau), the field is trained on
            dx/dt = srfmp_position_gain Log_x(x1) and conditioned on tau, and the flow converges to the support of the
            actions however long it is integrated (LaSalle's invariance principle), so that one or two steps, or a
            solve past its end, still land on the data.
        srfmp_position_gain: lambda_x of SRFMP, the rate at which the flow pulls x toward the data; the solve's first
            step is 1 / lambda_x, with which one Euler step lands on the predicted chunk. The paper uses 2.5.
        srfmp_time_gain: lambda_tau of SRFMP, the rate at which the pseudo-time tends to 1. The paper uses 2.5.
        srfmp_initial_time_share: The share of SRFMP's training pseudo-times drawn at tau = 0 exactly, the only time
            at which a one-step solve evaluates the field (the others uniform in [0, 1)); our choice, not the paper's
            (docs/srfmp.md). Training only.
        srfmp_integration_time: The time T at which an SRFMP solve ends: `ode_steps` - 1 equal steps follow the
            first one (1 / srfmp_position_gain) up to T; one step ends at 1 / srfmp_position_gain. At least that first
            step. May change at any time, as the other sampling settings.
        sampling_temperature: Scale of the base distribution's sigmas when sampling actions (training always draws
            from the full base distribution). 1 samples the learned distribution as the paper does; below 1 the
            starts lie nearer the base mean, where the field is best trained, so the chunks vary less from one replan
            to the next (smoother motions, fewer late kicks at rest); 0 makes the policy deterministic.
        ode_solver: "euler", "midpoint" or "rk4" (fixed-step, geodesic, any manifold) or "dopri5" (adaptive,
            torchdyn, Euclidean only).
        ode_steps: Number of steps of the fixed-step solvers.
        ode_atol: Absolute tolerance of dopri5.
        ode_rtol: Relative tolerance of dopri5.
        compiled_sampler: Run each fixed-step solve on the CPU as one compiled function (numba, this package's
            `compiled` extra; `policy.compiled_sampler`) instead of one tensor operation after another: the same
            chunks to float32 rounding, at the cost of the arithmetic at small batch sizes, for real-time control.
            The first solve in a process loads or compiles the function (seconds). Solves on other devices, in
            other dtypes or with dopri5 keep the tensor path.
        manifold_atol: States farther than this from the manifold (in norm) are rejected as bad input.
        episode_base_sample: Draw one base sample per episode (at the first chunk after `reset()`) and start
            every chunk's flow from it, so that consecutive chunks differ only by what the observations change;
            False draws a new one for every chunk, as the paper does.
        continuation_schedule: How a new chunk continues the previous one (`geometry.chunk_continuation`): each row
            is moved along its geodesic toward the previous chunk's plan for the same step by RTC's soft mask:
            "exp" or "linear" decay over the left-over rows, "ones" (the left-over replaces the new rows), "zeros"
            (ignored beyond the inference delay). In `select_action` the left-over is the previous chunk's
            unexecuted tail; `predict_action_chunk` takes it from LeRobot's real-time chunking engine.
        smoothing_degree: Degree of the polynomial in time that each chunk is refitted with, in the tangent space
            at the last executed action, together with the executed actions before it (so that the motion goes on
            with its velocity and acceleration); None keeps the chunk as sampled. Capped at the number of fitted
            points minus one.
        smoothing_past_steps: Executed actions, before and including the last one, that the refit continues.
        smoothing_past_weight: Weight of each executed action's squared error in the refit, against 1 for each
            row of the chunk: large values make the fitted motion pass through them.
        smoothing_jerk_weight: Weight of the fitted motion's squared third differences (its jerk per step, in the
            normalized action space) in the refit, over the executed actions and the chunk, against 1 for each
            row's squared error: larger values trade following the chunk for a smoother switch; 0 fits the rows
            alone.
        start_from_state: The first chunk of an episode continues from the observed state as if it were the last
            executed action, so that the motion starts where the robot is, without a jump. For actions that command
            the state (the action is the next state: the same feature size, manifold and normalization statistics,
            checked when the processors are made from a dataset's statistics); False starts the first chunk free.
            None (the default) takes the dataset's declaration when the policy is built from a dataset: True where
            its action declares it commands `observation.state`, as the LASA converter's datasets do
            (`lerobot_rfmp.policy.feature_manifolds`), and the policy conditions on the state (not
            `use_state=false` with images: such a policy runs from pixels); False otherwise.
        ema_decay: Decay of the exponential moving average of the weights; the averaged weights are the ones used
            for inference. The decay is warmed up as min(ema_decay, (1 + n) / (10 + n)) over the first updates.
        optimizer_lr: Adam learning rate.
        optimizer_betas: Adam betas.
        optimizer_eps: Adam epsilon.
        optimizer_weight_decay: Adam weight decay.
    """

    # Inputs / output structure.
    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    # Geometry.
    manifold: str | None = None
    factor_normalization_mapping: dict[str, NormalizationMode] | None = None

    # Receding horizon and observation vector.
    horizon: int = 16
    n_action_steps: int = 1
    context_window: int = 50

    # Training signal per loaded sample.
    references_per_sample: int | None = None
    samples_per_reference: int | None = None
    observation_stride: int | None = None
    hold_final_action: bool = True
    references_past_end: int = 100
    state_noise_std: float = 0.06

    # Vision.
    use_state: bool = True
    image_feature_dim: int = 64
    spatial_softmax_num_keypoints: int = 32
    image_encoder_stages: int | None = None
    pretrained_backbone_weights: str | None = None
    resize_shape: tuple[int, int] | None = None
    crop_ratio: float | None = None
    crop_is_random: bool = True
    image_encoder_dtype: str | None = None
    use_separate_rgb_encoder_per_camera: bool = False
    training_recipe: str | None = None
    in_memory_windows: bool | None = None

    # Vector field.
    hidden_dim: int = 64
    num_layers: int = 5

    # Base distribution.
    euclidean_base_sigma: float = 1.0
    sphere_base_sigma: float = 0.5
    sphere_base_distribution: str = "wrapped_gaussian"

    # Flow.
    flow_type: str = "rfmp"
    srfmp_position_gain: float = 2.5
    srfmp_time_gain: float = 2.5
    srfmp_integration_time: float = 1.0
    srfmp_initial_time_share: float = 0.25

    # Inference.
    sampling_temperature: float = 0.25
    ode_solver: str = "euler"
    ode_steps: int = 10
    ode_atol: float = 1e-4
    ode_rtol: float = 1e-4
    compiled_sampler: bool = False
    manifold_atol: float = 1e-3
    episode_base_sample: bool = False
    continuation_schedule: str = "linear"
    smoothing_degree: int | None = 3
    smoothing_past_steps: int = 3
    smoothing_past_weight: float = 100.0
    smoothing_jerk_weight: float = 100.0
    start_from_state: bool | None = None

    # Training.
    ema_decay: float = 0.999
    optimizer_lr: float = 1e-3
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        with config_errors_logged("RFMPConfig"):
            self.check_settings()
        if self.manifold is not None:
            self._normalize_for_manifold()

    @property
    def normalizes_per_factor(self) -> bool:
        """Whether the state and action are normalized factor by factor: on a product with a sphere factor."""
        spec = self.manifold or "euclidean"
        return is_product(spec) and has_sphere_factor(spec)

    def _normalize_for_manifold(self) -> None:
        """Make the normalization follow the (known) manifold: per-dimension scaling takes unit vectors off the
        sphere, so LeRobot's normalizer leaves the state and action alone on a manifold with a sphere factor; on
        a product the Euclidean factors keep their modes in `factor_normalization_mapping`."""
        if not has_sphere_factor(self.manifold):
            return
        whole = ("STATE", "ACTION")
        if self.normalizes_per_factor and self.factor_normalization_mapping is None:
            self.factor_normalization_mapping = {
                key: self.normalization_mapping.get(key, NormalizationMode.IDENTITY) for key in whole
            }
        self.normalization_mapping = {**self.normalization_mapping, **dict.fromkeys(whole, NormalizationMode.IDENTITY)}

    def resolve_manifold(self, dataset_meta: Any = None) -> str:
        """Set `manifold` from the dataset's declaration where it is None, check it against the declaration
        otherwise, and make the normalization follow it; set an unset `start_from_state` from the dataset's
        declaration too. Returns the manifold.

        dataset_meta: a `LeRobotDatasetMetadata` (or its `features`), or None: then a manifold that is still None
            becomes "euclidean" and a given one is kept.
        Raises ValueError (logged, for `lerobot-train`'s terminal) when the state and the action declare different
        manifolds, or `manifold` differs from the declaration.
        """
        with config_errors_logged("RFMPConfig"):
            declared = _declared_manifolds(dataset_meta)
            if len(declared) == 2 and not _same_manifold(*declared[ACTION], *declared[OBS_STATE]):
                raise ValueError(
                    f"The dataset declares the manifold '{declared[ACTION][0]}' for '{ACTION}' and "
                    f"'{declared[OBS_STATE][0]}' for '{OBS_STATE}': RFMP needs its state and action on one manifold."
                )
            if self.manifold is None:
                if not declared and dataset_meta is not None:
                    _LOGGER.warning(
                        "The dataset declares no manifold for '%s' (features[key]['info']['manifold'] in "
                        "meta/info.json): RFMP treats it as Euclidean. Pass --policy.manifold=sphere, or a product such "
                        "as euclidean:3,sphere:4,euclidean:1, if it is not.",
                        ACTION,
                    )
                self.manifold = next(iter(declared.values()), ("euclidean", None))[0]
                # Kept for the error below: a manifold filled in here was never the user's.
                self._manifold_origin = (
                    "the default of a policy built without a dataset: build it with the dataset's metadata"
                    if not declared
                    else "the declaration of the dataset it was first built with"
                )
            for key, (spec, dim) in declared.items():
                if not _same_manifold(self.manifold, dim, spec, dim):
                    origin = getattr(
                        self,
                        "_manifold_origin",
                        "`--policy.manifold`, or the one a loaded checkpoint was trained on: leave `--policy.manifold` "
                        "out to take the dataset's",
                    )
                    raise ValueError(
                        f"The policy's manifold '{self.manifold}' ({origin}) differs from the manifold '{spec}' that "
                        f"the dataset declares for '{key}'."
                    )
            if self.start_from_state is None and dataset_meta is not None:
                # A policy that sees only images is meant to run from pixels, without the state.
                sees_state = self.use_state or not self.image_features
                self.start_from_state = sees_state and commanded_feature(dataset_meta, ACTION) == OBS_STATE
            self.check_settings()
        self._normalize_for_manifold()
        return self.manifold

    def resolve_training_recipe(self) -> None:
        """Fill the recipe's fields left at None (`lerobot_rfmp.policy.training_recipe`), once the inputs are known: from
        `input_features` where they are set, else from the dataset `lerobot-train`'s command line names, else as a
        state-based policy. A config that sets every window field keeps them ("custom"). Logs the choice."""
        unset = [name for name in (*WINDOW_FIELDS, *IMAGE_FIELDS) if getattr(self, name) is None]
        if self.training_recipe is None and not any(name in unset for name in WINDOW_FIELDS):
            # The window is the config's own: frames keep their size unless it says otherwise.
            self.training_recipe = "custom"
        if self.training_recipe == "custom":
            unset = [name for name in unset if name == "image_encoder_stages"]
        if self.training_recipe is not None and not unset:
            return
        if self.input_features:
            image_shapes = {key: tuple(feature.shape) for key, feature in self.image_features.items()}
        else:
            image_shapes = command_line_image_shapes() or {}
        recipe = choose_recipe(image_shapes, self.context_window)
        filled = {name: recipe.values[name] for name in unset if name in recipe.values}
        if not filled and self.training_recipe is not None:
            return
        if self.training_recipe is None:
            self.training_recipe = recipe.name
        elif self.training_recipe == "state" and recipe.name == "visuomotor":
            _LOGGER.warning(
                "RFMP's training window was chosen before the policy's image features were known (the state recipe: "
                "long windows of consecutive frames, which cost a decoded and encoded image per frame and camera). "
                "Set `references_per_sample`, `samples_per_reference` and `observation_stride` for images."
            )
        for name, value in filled.items():
            setattr(self, name, value)
        kept = [
            name for name in (*WINDOW_FIELDS, *IMAGE_FIELDS) if name not in filled and getattr(self, name) is not None
        ]
        _LOGGER.info(
            "RFMP training recipe '%s' (%s): %s%s",
            self.training_recipe,
            recipe.reason,
            ", ".join(f"{name}={value}" for name, value in filled.items()) or "nothing to fill",
            f"; kept from the config: {', '.join(kept)}" if kept else "",
        )
        with config_errors_logged("RFMPConfig"):
            self.check_settings()

    def check_settings(self) -> None:
        """Raise ValueError naming the first setting that is invalid (the policy checks again before sampling)."""
        check_numeric_settings(dataclass_settings(self), SETTING_INTERVALS)
        if self.manifold is not None:
            parse_manifold_spec(self.manifold)
        if self.resize_shape is not None and len(self.resize_shape) != 2:
            raise ValueError(f"`resize_shape` must be a (height, width) pair. Got {self.resize_shape}.")
        if self.image_encoder_dtype not in IMAGE_ENCODER_DTYPES:
            raise ValueError(
                f"`image_encoder_dtype` must be one of {IMAGE_ENCODER_DTYPES}. Got '{self.image_encoder_dtype}'."
            )
        if self.flow_type not in FLOW_TYPES:
            raise ValueError(f"`flow_type` must be one of {FLOW_TYPES}. Got '{self.flow_type}'.")
        if self.sphere_base_distribution not in SPHERE_BASE_DISTRIBUTIONS:
            raise ValueError(
                f"`sphere_base_distribution` must be one of {SPHERE_BASE_DISTRIBUTIONS}. "
                f"Got '{self.sphere_base_distribution}'."
            )
        if self.training_recipe not in TRAINING_RECIPES:
            raise ValueError(f"`training_recipe` must be one of {TRAINING_RECIPES}. Got '{self.training_recipe}'.")
        if self.observation_stride is not None and self.context_window % self.observation_stride:
            raise ValueError(
                f"`context_window` ({self.context_window}) must be a multiple of `observation_stride` "
                f"({self.observation_stride}): context frames lie on the stride's grid."
            )
        self.check_n_action_steps()
        if self.references_past_end > 0 and not self.hold_final_action:
            raise ValueError(
                "`references_past_end` must be 0 unless `hold_final_action` is set (references past the end rest "
                f"at the last frame). Got {self.references_past_end} with hold_final_action=False."
            )
        self.check_sampling_settings()

    def check_n_action_steps(self) -> None:
        """Raise ValueError (TypeError) unless `n_action_steps` is an integer from 1 to `horizon` (the policy checks
        it at every `reset()` and replan: it may change between episodes)."""
        check_numeric_settings({"n_action_steps": self.n_action_steps}, {"n_action_steps": AT_LEAST_ONE})
        if isinstance(self.n_action_steps, bool) or not isinstance(self.n_action_steps, int):
            raise TypeError(f"`n_action_steps` must be an integer. Got {self.n_action_steps!r}.")
        if self.n_action_steps > self.horizon:
            raise ValueError(
                f"`n_action_steps` ({self.n_action_steps}) cannot exceed the prediction `horizon` ({self.horizon}): "
                "a chunk only holds `horizon` actions."
            )

    def check_sampling_settings(self) -> None:
        """Check only `SAMPLING_SETTINGS`, the fields a built policy reads at every replan (it checks them there)."""
        check_numeric_settings(
            {name: getattr(self, name) for name in SAMPLING_SETTINGS},
            {name: SETTING_INTERVALS[name] for name in SAMPLING_SETTINGS if name in SETTING_INTERVALS},
        )
        if self.continuation_schedule not in PREFIX_SCHEDULES:
            raise ValueError(
                f"`continuation_schedule` must be one of {PREFIX_SCHEDULES}. Got '{self.continuation_schedule}'."
            )
        first_step = 1 / self.srfmp_position_gain
        if self.flow_type == "srfmp" and self.srfmp_integration_time < first_step:
            raise ValueError(
                f"`srfmp_integration_time` ({self.srfmp_integration_time}) must be at least the first step of an "
                f"SRFMP solve, 1 / srfmp_position_gain = {first_step:.4g}."
            )
        if self.compiled_sampler:
            check_compiled_sampler_available()
        # Before the manifold is known (`resolve_manifold`), only the solver's name can be checked.
        check_solver(self.ode_solver, self.manifold is None or is_euclidean(self.manifold), self.manifold)

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
        )

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """Check the dataset's features against the config; raises ValueError naming the offending feature."""
        if self.robot_state_feature is None and not self.image_features:
            raise ValueError(
                "RFMP needs the state feature 'observation.state' or an image feature among the input features. "
                f"Got {sorted(self.input_features)}."
            )
        if self.action_feature is None:
            raise ValueError(
                f"RFMP needs the feature 'action' among the output features. Got {sorted(self.output_features)}."
            )
        vectors = [("action", self.action_feature)]
        if self.robot_state_feature is not None:
            vectors.append(("observation.state", self.robot_state_feature))
        for key, feature in vectors:
            if len(feature.shape) != 1:
                raise ValueError(f"`{key}` must be a vector; got shape {tuple(feature.shape)}.")
            try:
                factor_slices(self.manifold, feature.shape[0])
            except ValueError as error:
                raise ValueError(
                    f"`{key}` of dimension {feature.shape[0]} does not fit the manifold: {error}"
                ) from error
        self.resolve_training_recipe()  # the window's size below is the recipe's where the config leaves it unset
        action_dim = self.action_feature.shape[0]
        values = self.references_per_sample * self.samples_per_reference * self.horizon * action_dim
        if values > MAX_TRAINING_CHUNK_VALUES:
            raise ValueError(
                f"`horizon` {self.horizon} is out of proportion: each loaded training sample would expand to "
                f"references_per_sample ({self.references_per_sample}) x samples_per_reference "
                f"({self.samples_per_reference}) chunks of horizon x action dimension ({self.horizon} x {action_dim}) "
                f"values, {values:.3g} ({4 * values / 2**20:.0f} MiB in float32) per sample before the batch size, "
                f"and the vector field's first and last layers would have {self.horizon * action_dim} x "
                f"{self.hidden_dim} weights each. At most {MAX_TRAINING_CHUNK_VALUES} values per sample: lower "
                "`horizon` (the paper uses 8) or `references_per_sample`."
            )
        if self.start_from_state and (
            self.robot_state_feature is None or self.robot_state_feature.shape != self.action_feature.shape
        ):
            state_shape = None if self.robot_state_feature is None else tuple(self.robot_state_feature.shape)
            raise ValueError(
                "`start_from_state` takes the observed state for the last executed action, so it needs "
                f"'observation.state' of the action's shape {tuple(self.action_feature.shape)}. Got {state_shape}."
            )
        if self.in_memory_windows and self.image_features:
            raise ValueError(
                "`in_memory_windows` holds the state and action in memory, not images: leave it unset (or false) for "
                f"a policy that sees the images {sorted(self.image_features)}."
            )
        shapes = {tuple(feature.shape) for feature in self.image_features.values()}
        for key, feature in self.image_features.items():
            if len(feature.shape) != 3 or feature.shape[0] != 3:
                raise ValueError(f"`{key}` must be a (3, height, width) image; got shape {tuple(feature.shape)}.")
        if len(shapes) > 1:
            raise ValueError(f"All image features must have the same shape. Got {sorted(shapes)}.")

    @property
    def gathers_windows_in_memory(self) -> bool:
        """Whether training gathers its windows from the dataset held in memory (`in_memory_windows`; None: where
        `lerobot-train`'s dataset is found locally and has no images, and the policy sees none)."""
        if self.in_memory_windows is not None:
            return self.in_memory_windows
        return not self.image_features and command_line_image_shapes() == {}

    @property
    def observation_delta_indices(self) -> list | None:
        # With windows gathered in memory LeRobot's loader delivers the sampled frames alone.
        return None if self.gathers_windows_in_memory else self.observation_window

    @property
    def action_delta_indices(self) -> list | None:
        return None if self.gathers_windows_in_memory else self.action_window

    @property
    def observation_window(self) -> list:
        """The observation frames of a training window, relative to its sampled frame."""
        self.resolve_training_recipe()
        # `references_per_sample` references `observation_stride` frames apart, the last one `references_past_end`
        # steps after the sampled frame, the first one with `context_window` frames behind it.
        stride, last_reference = self.observation_stride, self.references_past_end
        num_observations = self.context_window // stride + self.references_per_sample
        return list(range(last_reference - stride * (num_observations - 1), last_reference + 1, stride))

    @property
    def action_window(self) -> list:
        """The action frames of a training window, relative to its sampled frame."""
        self.resolve_training_recipe()
        # Every frame from the first reference to the end of the last reference's chunk.
        first_reference = self.references_past_end - self.observation_stride * (self.references_per_sample - 1)
        return list(range(first_reference, self.references_past_end + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None


def _declared_manifolds(dataset_meta: Any) -> dict[str, tuple[str, int]]:
    """The manifold spec and the dimension of the action and the state where the dataset declares a manifold."""
    if dataset_meta is None:
        return {}
    features = dataset_meta if isinstance(dataset_meta, Mapping) else dataset_meta.features
    declared = {}
    for key in (ACTION, OBS_STATE):
        spec = feature_manifold(features, key)
        if spec is not None:
            declared[key] = (spec, tuple(features[key]["shape"])[-1])
    return declared


def _same_manifold(first: str, first_dim: int, second: str, second_dim: int) -> bool:
    """Whether two specs name the same manifold on their features: the same factors ("sphere" is "sphere:4" on a 4-D
    feature), or one and the same single factor on features of any sizes (a 39-D state and a 4-D action are both
    Euclidean)."""
    try:
        first_factors, second_factors = parse_manifold_spec(first, first_dim), parse_manifold_spec(second, second_dim)
    except ValueError:  # a spec that does not fit its feature's dimension
        return False
    if len(first_factors) == len(second_factors) == 1:
        return first_factors[0][0] == second_factors[0][0]
    return first_factors == second_factors
