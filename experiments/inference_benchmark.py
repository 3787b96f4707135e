"""The replan time of RFMP at batch size 1: its sampler (the default inference path) against the reference path (the
general solver on the field's training forward, `RFMPModel.reference_sample_chunk`) and LeRobot's diffusion policy
at the CPU training size with 10 DDIM steps at the same horizon, on the state sizes of R^2, S^2, the pose and
MetaWorld, timed in turns in one process (`inference_timing.time_replans`), as a table, JSON and a docs page.

The weights are freshly initialized: the cost of a replan does not depend on them for the fixed-step solvers and
the diffusion samplers. RFMP replans as under real-time chunking (`time_replans`'s `continued`): the blend toward
the left-over and the refit are part of every replan.
"""

import contextlib
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from experiments.definitions import CONFIGS_DIR
from experiments.inference_timing import CONTINUED_DELAY, CONTINUED_LEFT_OVER_START, time_replans
from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.policy.compiled_sampler import COMPILED_MAX_BATCH
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

PATHS = ("compiled", "sampler", "reference", "diffusion")
BFLOAT16_FLAGS = ("avx512_bf16", "amx_bf16")  # the CPU flags the page names
DP_DOWN_DIMS = (64, 128, 256)  # the CPU training size of the diffusion configs
DP_OBS_STEPS, DP_SCHEDULER, DP_STEPS = 2, "DDIM", 10


@dataclass(frozen=True)
class Size:
    """A state size of the benchmark.

    Args:
        name: Its name in the table.
        manifold: The manifold of the state and action.
        state_dim: The state's dimension.
        action_dim: The action's dimension.
        settings: RFMPConfig fields other than the defaults.
        target_ms: The most milliseconds a replan of the sampler may take (the project's target).
    """

    name: str
    manifold: str
    state_dim: int
    action_dim: int
    settings: dict = field(default_factory=dict)
    target_ms: float = 0.25


def metaworld_settings() -> dict:
    """The chunking, context and solver fields of `configs/rfmp_metaworld.json`."""
    fields = ("horizon", "n_action_steps", "context_window", "ode_solver", "ode_steps", "sampling_temperature")
    policy = json.loads((CONFIGS_DIR / "rfmp_metaworld.json").read_text())["policy"]
    return {name: policy[name] for name in fields if name in policy}


SIZES = (
    Size("R^2", "euclidean", 2, 2),
    Size("S^2", "sphere", 3, 3),
    Size("pose", "euclidean:3,sphere:4,euclidean:1", 8, 8),
    Size("MetaWorld", "euclidean", 39, 4, metaworld_settings(), target_ms=0.3),
)
BATCH_SIZES = (1, 2, 4, 8, 16, 64)  # of the solve alone, compiled against the tensor path
METAWORLD_SPEEDUP_TARGET = 1000.0  # at least this many times faster than DP at the CPU size with DDIM-10


def make_rfmp(size: Size, compiled: bool = False) -> RFMPPolicy:
    torch.manual_seed(0)
    config = RFMPConfig(
        manifold=size.manifold,
        device="cpu",
        compiled_sampler=compiled,
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (size.state_dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (size.action_dim,))},
        **size.settings,
    )
    return RFMPPolicy(config)


def make_diffusion(size: Size, horizon: int):
    """LeRobot's diffusion policy at the CPU size; it needs an image or an environment state besides the state, so
    it sees a copy of the state as its environment state."""
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    state = PolicyFeature(FeatureType.STATE, (size.state_dim,))
    torch.manual_seed(0)
    config = DiffusionConfig(
        device="cpu",
        n_obs_steps=DP_OBS_STEPS,
        horizon=horizon,
        n_action_steps=horizon - DP_OBS_STEPS + 1,
        down_dims=DP_DOWN_DIMS,
        noise_scheduler_type=DP_SCHEDULER,
        num_inference_steps=DP_STEPS,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        input_features={OBS_STATE: state, OBS_ENV_STATE: PolicyFeature(FeatureType.ENV, (size.state_dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (size.action_dim,))},
    )
    return DiffusionPolicy(config)


def observation(size: Size) -> dict[str, torch.Tensor]:
    """One frame at batch size 1, on the manifold: the state at the origin, sphere factors at their pole."""
    state = torch.zeros(1, size.state_dim)
    for part in ActionSpace(size.manifold, size.state_dim).chunk_geometry.sphere_parts:
        state[0, part.stop - 1] = 1.0  # on the pose's S^3: the unit quaternion (qw, qx, qy, qz) = (0, 0, 0, 1)
    return {OBS_STATE: state, OBS_ENV_STATE: state.clone()}


@contextlib.contextmanager
def reference_path(policy: RFMPPolicy):
    """`policy` sampling by the reference path (`RFMPModel.reference_sample_chunk`) while in the context."""
    policy.ema_model.sample_chunk = policy.ema_model.reference_sample_chunk
    try:
        yield policy
    finally:
        del policy.ema_model.sample_chunk


def measure(sizes=SIZES, rounds: int = 50, warmup: int = 5, diffusion: bool = True) -> list[dict]:
    """One row per size and path: the timing of `time_replans`, all paths and sizes in turns, one process."""
    policies, reference_policies = {}, []
    for size in sizes:
        policies[(size.name, "compiled")] = (make_rfmp(size, compiled=True), observation(size))
        rfmp = make_rfmp(size)
        policies[(size.name, "sampler")] = (rfmp, observation(size))
        reference = make_rfmp(size)
        reference_policies.append(reference)
        policies[(size.name, "reference")] = (reference, observation(size))
        if diffusion:
            policies[(size.name, "diffusion")] = (make_diffusion(size, rfmp.config.horizon), observation(size))
    named = {f"{size} {path}": policy for (size, path), policy in policies.items()}
    continued = [name for name, (policy, _) in named.items() if isinstance(policy, RFMPPolicy)]
    with contextlib.ExitStack() as stack:
        for policy in reference_policies:
            stack.enter_context(reference_path(policy))
        timings = time_replans(named, rounds=rounds, warmup=warmup, continued=continued)
    rows = []
    for (size, path), (policy, _) in policies.items():
        timing = timings[f"{size} {path}"].to_dict()
        config = policy.config
        rows.append(
            {
                "size": size,
                "path": path,
                "parameters": sum(
                    p.numel() for p in (policy.ema_model if path != "diffusion" else policy).parameters()
                ),
                "horizon": config.horizon,
                "solver": f"{config.ode_solver} {config.ode_steps}" if path != "diffusion" else f"DDIM {DP_STEPS}",
                **{key: value for key, value in timing.items() if key != "times_ms"},
                "times_ms": timing["times_ms"],
            }
        )
    return rows


def measure_batch_sizes(sizes=SIZES, batch_sizes=BATCH_SIZES, repeats: int = 3) -> list[dict]:
    """The solve alone (`RFMPModel.sample_chunk`), compiled and on the tensor path, at each batch size: the best of
    `repeats` means over calls made in turns (the two paths one after the other), in one process."""
    rows = []
    for size in sizes:
        policy = make_rfmp(size, compiled=True)
        model, config = policy.ema_model, policy.config
        with torch.inference_mode():
            for batch_size in batch_sizes:
                features = torch.zeros(batch_size, model.feature_dim)
                observation = model.observation_vector(features, features, torch.ones(batch_size))
                x0 = (
                    model.sample_base(batch_size, features)
                    .repeat(1, config.horizon)
                    .view(batch_size, config.horizon, -1)
                )
                calls = max(5, 500 // batch_size)
                best = {}
                for _ in range(repeats):
                    for compiled in (True, False):
                        # Past `COMPILED_MAX_BATCH` the policy keeps the tensor path: time the compiled one anyway.
                        config.compiled_sampler = compiled
                        with _compiled_at_any_batch(compiled):
                            model.sample_chunk(x0, observation)
                            start = time.perf_counter()
                            for _ in range(calls):
                                model.sample_chunk(x0, observation)
                        mean_ms = 1000.0 * (time.perf_counter() - start) / calls
                        best[compiled] = min(best.get(compiled, mean_ms), mean_ms)
                rows.append(
                    {"size": size.name, "batch_size": batch_size, "compiled_ms": best[True], "tensor_ms": best[False]}
                )
    return rows


@contextlib.contextmanager
def _compiled_at_any_batch(compiled: bool):
    """The compiled solve at any batch size while in the context, where `compiled`."""
    from lerobot_rfmp.policy import modeling_rfmp

    applies = modeling_rfmp.compiled_solve_applies
    if compiled:
        modeling_rfmp.compiled_solve_applies = lambda x0, method: True
    try:
        yield
    finally:
        modeling_rfmp.compiled_solve_applies = applies


def batch_size_table(rows: list[dict]) -> str:
    lines = ["| size | batch size | compiled ms | tensor path ms | tensor / compiled |", "|---|---|---|---|---|"]
    for row in rows:
        ratio = row["tensor_ms"] / row["compiled_ms"]
        lines.append(
            f"| {row['size']} | {row['batch_size']} | {row['compiled_ms']:.3f} | {row['tensor_ms']:.3f} | {ratio:.2f} |"
        )
    return "\n".join(lines)


def check_targets(measurements: list[list[dict]], sizes=SIZES) -> list[dict]:
    """The targets per size, judged on the median over the measurements of each one's median."""
    targets = []
    for size in sizes:
        medians = {path: _median_of_medians(measurements, size.name, path) for path in PATHS}
        fastest = min(("compiled", "sampler"), key=lambda path: medians[path])
        targets.append(
            _target(f"{size.name}: replan ({fastest}) <= {size.target_ms} ms", medians[fastest], size.target_ms, "<=")
        )
        if size.name == "MetaWorld" and medians["diffusion"] is not None:
            speedup = medians["diffusion"] / medians[fastest]
            targets.append(
                _target(f"MetaWorld: DP DDIM-10 / {fastest} >= 1000", speedup, METAWORLD_SPEEDUP_TARGET, ">=")
            )
    return targets


def _target(name: str, value: float | None, bound: float, sense: str) -> dict:
    met = None if value is None else (value <= bound if sense == "<=" else value >= bound)
    return {"target": name, "value": value, "met": met}


def target_line(target: dict) -> str:
    value = "not measured" if target["value"] is None else f"{target['value']:,.3f}"
    return f"{target['target']}: {value} -> {({True: 'met', False: 'missed', None: 'n/a'})[target['met']]}"


def _median_of_medians(measurements: list[list[dict]], size: str, path: str) -> float | None:
    values = sorted(r["median_ms"] for rows in measurements for r in rows if (r["size"], r["path"]) == (size, path))
    return values[len(values) // 2] if values else None


def markdown_table(measurements: list[list[dict]]) -> str:
    """Per size and path: the median of each measurement (its spread), and the ratios to the sampler."""
    lines = [
        "| size | path | parameters | horizon | solver | median ms per measurement | p90 ms (first) | x sampler |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in measurements[0]:
        medians = [
            r["median_ms"]
            for rows in measurements
            for r in rows
            if (r["size"], r["path"]) == (row["size"], row["path"])
        ]
        sampler = _median_of_medians(measurements, row["size"], "sampler")
        ratio = _median_of_medians(measurements, row["size"], row["path"]) / sampler
        params = f"{row['parameters'] / 1e6:.1f}M" if row["parameters"] >= 1e6 else f"{row['parameters'] / 1e3:.0f}K"
        lines.append(
            f"| {row['size']} | {row['path']} | {params} | {row['horizon']} | {row['solver']} | "
            f"{', '.join(f'{m:.3f}' for m in medians)} | {row['p90_ms']:.3f} | {ratio:,.1f} |"
        )
    return "\n".join(lines)


def environment(argv: list[str]) -> dict:
    """What the page names: the command, the date, the CPU and its bfloat16 flags, the load, the versions."""
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    model = next((line.split(":", 1)[1].strip() for line in lscpu.splitlines() if line.startswith("Model name")), "")
    flags = next((line.split(":", 1)[1].split() for line in lscpu.splitlines() if line.startswith("Flags")), [])
    return {
        "command": " ".join(["OMP_NUM_THREADS=" + os.environ.get("OMP_NUM_THREADS", ""), "python", *argv]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": model or platform.processor(),
        "cpu_flags": [flag for flag in BFLOAT16_FLAGS if flag in flags],
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "lerobot": version("lerobot"),
        "python": platform.python_version(),
    }


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def docs_page(result: dict) -> str:
    env = result["environment"]
    flags = ", ".join(f"{flag} {'yes' if flag in env['cpu_flags'] else 'no'}" for flag in BFLOAT16_FLAGS)
    loads = "\n".join(f"  - {when}: `{load}`" for when, load in result["uptime"])
    targets = "\n".join(f"- {target_line(target)}" for target in result["targets"])
    return f"""# Inference benchmark: one replan at batch size 1

Written by `scripts/benchmark_inference.py` from its JSON result; do not edit by hand.

- Command: `{env["command"]}`
- Date: {env["date"]}
- CPU: {env["cpu"]} ({env["cpu_count"]} cores, {flags}), {env["torch_threads"]} torch thread; torch {env["torch"]},
  LeRobot {env["lerobot"]}, Python {env["python"]}
- Load (`uptime`; the cores are shared with other work):
{loads}

What is timed: `predict_action_chunk` at batch size 1 under `torch.inference_mode`, after the history was filled,
each policy {result["settings"]["warmup"]} untimed calls, then {result["settings"]["rounds"]} rounds in which every
row makes one untimed and one timed call in turn (`experiments.inference_timing.time_replans`), in one process.
RFMP replans as under real-time chunking: each call continues the left-over of an earlier chunk (its rows from
{CONTINUED_LEFT_OVER_START} on) with an inference delay of {CONTINUED_DELAY}, so the blend and the refit of the
chunk continuation are in every replan. Rows:

- `compiled`: the sampler with `compiled_sampler=true` (`policy/compiled_sampler.py`, numba): the observation
  vector's response with the solve, the base sample's points, the chunk continuation and the point checks of the
  state, the left-over and the chunk are compiled functions, equal to the sampler's to float32 rounding; the rest
  of the replan (the context draw, the random draws, the bookkeeping) is the sampler's.
- `sampler`: RFMP's default inference path (`ode_solvers.sample_flow` on the folded field and the action space's
  `ChunkGeometry`), with the config's defaults (16 actions, Euler 10) or, for MetaWorld (39-D state, 4-D action),
  the chunking and solver of `configs/rfmp_metaworld.json`.
- `reference`: the same policy sampling by the general solver on the field's training forward and geoopt's
  manifold (`RFMPModel.reference_sample_chunk`), which the sampler equals to 1e-6 (`tests/policy/test_sampling_paths.py`).
- `diffusion`: LeRobot's diffusion policy at the CPU training size (U-Net {"-".join(map(str, DP_DOWN_DIMS))}),
  {DP_SCHEDULER} with {DP_STEPS} steps, {DP_OBS_STEPS} observation steps, at the same horizon, seeing a copy of the
  state as its environment state.

The weights are freshly initialized (the cost does not depend on them). The measurement was made
{len(result["measurements"])} times in a row; the table gives each measurement's median and the ratio of the
median of those medians to the sampler's.

{result["markdown"]}

Targets (on the median of the measurements' medians):
{targets}
{batch_section(result.get("batch_sizes", []))}"""


def batch_section(rows: list[dict]) -> str:
    if not rows:
        return ""
    return f"""
## Batch size

The solve alone (`RFMPModel.sample_chunk`: the field's conditioning and the ODE steps), compiled
(`compiled_sampler=true`) and on the tensor path, per call (the best of three means over calls made in turns, in
the same process after the table above). The compiled function integrates one chunk after another, the tensor path
all of them at once with batched matrix products: the policy takes the compiled solve up to
`compiled_sampler.COMPILED_MAX_BATCH` = {COMPILED_MAX_BATCH} chunks.

{batch_size_table(rows)}
"""


def main(argv: list[str] | None = None) -> None:
    import argparse

    from experiments.commands import check_output_files

    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", type=Path, default=Path("outputs/benchmark_inference.json"), help="JSON file")
    parser.add_argument("--docs", type=Path, help="the Markdown page to write from the result (docs/benchmark.md)")
    parser.add_argument("--rounds", type=int, default=50, help="timed replans per row and measurement")
    parser.add_argument("--warmup", type=int, default=5, help="untimed replans per row before timing")
    parser.add_argument("--measurements", type=int, default=3, help="times the whole measurement is made")
    parser.add_argument("--no-diffusion", action="store_true", help="RFMP's rows only")
    parser.add_argument(
        "--no-batch-sizes", dest="batch_sizes", action="store_false", help="skip the solve at larger batch sizes"
    )
    args = parser.parse_args(argv)
    check_output_files(parser, {"--output": args.output, "--docs": args.docs})
    start = time.perf_counter()
    loads, measurements = [("before", uptime())], []
    for k in range(args.measurements):
        measurements.append(measure(rounds=args.rounds, warmup=args.warmup, diffusion=not args.no_diffusion))
        loads.append((f"after measurement {k + 1}", uptime()))
        print(f"measurement {k + 1}/{args.measurements}: {loads[-1][1]}", flush=True)
    batch_rows = measure_batch_sizes() if args.batch_sizes else []
    if batch_rows:
        loads.append(("after the batch sizes", uptime()))
    table = markdown_table(measurements)
    targets = check_targets(measurements)
    print(f"\n{table}\n\nTargets:")
    for target in targets:
        print(f"  {target_line(target)}")
    result = {
        "environment": environment(["scripts/benchmark_inference.py", *argv]),
        "settings": {"rounds": args.rounds, "warmup": args.warmup, "measurements": args.measurements},
        "uptime": loads,
        "measurements": measurements,
        "targets": targets,
        "markdown": table,
        "batch_sizes": batch_rows,
        "wall_s": time.perf_counter() - start,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n")
    if args.docs is not None:
        args.docs.write_text(docs_page(result))
    print(f"\nWrote {args.output}{f' and {args.docs}' if args.docs else ''} ({result['wall_s']:.0f} s)")
