"""Inference time per action chunk: RFMP (every solver and step count) against LeRobot's diffusion policy, in one run.

Usage:
    OMP_NUM_THREADS=1 python scripts/benchmark_inference.py --output outputs/benchmark_inference.json
    python scripts/benchmark_inference.py --quick   # a reduced grid, about a minute

Every row is timed by `experiments.inference_timing.time_action_chunks` (batch 1, `torch.inference_mode`, full
observation history, warm-up, then repeated `predict_action_chunk` calls; median and p90). The weights are freshly
initialized, not trained: the cost of a chunk does not depend on the weights for the fixed-step solvers and the
diffusion samplers (dopri5 adapts its steps to the field, so its row is only indicative for an untrained field).

Rows, for state-based input (`observation.state`) and visuomotor input (plus the 48x48 `observation.image`), on R^2
and S^2, on the CPU and on CUDA when present:
- RFMP (T_a = 8): euler, midpoint and rk4 at 1, 5, 10 and 20 steps; dopri5 on R^2. Visuomotor RFMP with the
  paper's full ResNet-18 in float32, and with the visuomotor configs' encoder (cut after stage 2) under bfloat16
  autocast (Euler, 10 steps), both images only as in the configs.
- LeRobot's diffusion policy (horizon 8, 2 observation steps), 100 DDPM steps and 10 DDIM steps, at the paper's size
  (U-Net down_dims 512-1024-2048, about 250M parameters) and at the CPU training size of our configs (64-128-256).
  State-based DP sees `observation.environment_state` (a copy of the state) besides the state, since LeRobot's
  diffusion policy needs an image or an environment state; the copy costs nothing measurable. Visuomotor DP at the
  CPU size with DDIM-10 also under bfloat16 autocast, the precision its visuomotor configs train with.

Speed-ups are the diffusion policy's median (paper size, same input, manifold and device; the CPU size when the
paper size is not in the run) divided by the row's median. The targets of the project are checked at the end.
"""

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature

from experiments.commands import check_output_files
from experiments.inference_timing import time_action_chunks
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

DIMS = {"euclidean": 2, "sphere": 3}
IMAGE_SHAPE = (3, 48, 48)
HORIZON, N_ACTION_STEPS, DP_OBS_STEPS = 8, 4, 2
DP_SIZES = {"paper": (512, 1024, 2048), "cpu": (64, 128, 256)}
DP_SAMPLERS = (("DDPM", 100), ("DDIM", 10))
RFMP_FIXED_SOLVERS = ("euler", "midpoint", "rk4")
RFMP_STEPS = (1, 5, 10, 20)


@dataclass
class Row:
    inputs: str  # "state" or "visuomotor"
    manifold: str
    device: str
    policy: str  # "rfmp" or "diffusion"
    size: str  # RFMP: "mlp"; diffusion: "paper" or "cpu"
    params: int
    sampler: str  # ODE solver or noise scheduler
    steps: int | None  # None for dopri5 (adaptive)
    timing: dict
    precision: str = "float32"  # or "bfloat16" (autocast)
    speedup_vs_ddpm100: float | None = None
    speedup_vs_ddim10: float | None = None


def parameter_count(policy: torch.nn.Module) -> int:
    """Parameters of the network that predicts (RFMP's EMA copy is not counted twice)."""
    if isinstance(policy, RFMPPolicy):
        return sum(p.numel() for p in policy.ema_model.parameters())
    return sum(p.numel() for p in policy.parameters())


def features(inputs: str, manifold: str, env_state: bool) -> tuple[dict, dict]:
    dim = DIMS[manifold]
    input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (dim,))}
    if inputs == "visuomotor":
        input_features["observation.image"] = PolicyFeature(FeatureType.VISUAL, IMAGE_SHAPE)
    elif env_state:
        input_features["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (dim,))
    return input_features, {"action": PolicyFeature(FeatureType.ACTION, (dim,))}


def observation(inputs: str, manifold: str, device: str, env_state: bool) -> dict[str, torch.Tensor]:
    """One frame at batch size 1: a state on the manifold (normalized units on R^2), a random image in [0, 1]."""
    generator = torch.Generator().manual_seed(0)
    state = torch.rand(1, DIMS[manifold], generator=generator) * 2 - 1
    if manifold == "sphere":
        state = state / state.norm(dim=-1, keepdim=True)
    frame = {"observation.state": state}
    if inputs == "visuomotor":
        frame["observation.image"] = torch.rand(1, *IMAGE_SHAPE, generator=generator)
    elif env_state:
        frame["observation.environment_state"] = state.clone()
    return {key: value.to(device) for key, value in frame.items()}


def make_rfmp(inputs: str, manifold: str, device: str, solver: str, steps: int, stages: int = 4) -> RFMPPolicy:
    input_features, output_features = features(inputs, manifold, env_state=False)
    config = RFMPConfig(
        use_state=inputs == "state",
        image_encoder_stages=stages,
        manifold=manifold,
        device=device,
        horizon=HORIZON,
        n_action_steps=N_ACTION_STEPS,
        ode_solver=solver,
        ode_steps=steps,
        input_features=input_features,
        output_features=output_features,
    )
    return RFMPPolicy(config).to(device)


def make_diffusion(inputs: str, manifold: str, device: str, size: str, scheduler: str, steps: int):
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    input_features, output_features = features(inputs, manifold, env_state=True)
    config = DiffusionConfig(
        device=device,
        n_obs_steps=DP_OBS_STEPS,
        horizon=HORIZON,
        n_action_steps=N_ACTION_STEPS,
        down_dims=DP_SIZES[size],
        noise_scheduler_type=scheduler,
        num_inference_steps=steps,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        input_features=input_features,
        output_features=output_features,
    )
    return DiffusionPolicy(config).to(device)


def time_row(policy, frame, args, slow: bool, precision: str = "float32") -> dict:
    device = next(policy.parameters()).device.type
    with torch.autocast(device, dtype=torch.bfloat16, enabled=precision == "bfloat16"):
        return _time_row(policy, frame, args, slow)


def _time_row(policy, frame, args, slow: bool) -> dict:
    if slow:
        timing = time_action_chunks(
            policy,
            frame,
            warmup=args.slow_warmup,
            repeats=args.repeats,
            min_repeats=args.min_repeats,
            max_seconds=args.max_seconds,
        )
    else:
        timing = time_action_chunks(policy, frame, warmup=args.warmup, repeats=args.repeats)
    return timing.to_dict()


def rfmp_grid(inputs: str, manifold: str, quick: bool) -> list[tuple[str, int, int, str]]:
    """(solver, steps, encoder stages, precision) of the RFMP rows."""
    if quick:
        grid = [("euler", 10), ("rk4", 10)]
    else:
        grid = [(solver, steps) for solver in RFMP_FIXED_SOLVERS for steps in RFMP_STEPS]
    if manifold == "euclidean":
        grid.append(("dopri5", 0))
    grid = [(solver, steps, 4, "float32") for solver, steps in grid]
    if inputs == "visuomotor":
        grid.append(("euler", 10, 2, "bfloat16"))  # the visuomotor configs' encoder and precision
    return grid


def dp_grid(inputs: str, sizes: tuple[str, ...]) -> list[tuple[str, str, int, str]]:
    """(size, scheduler, steps, precision) of the diffusion rows."""
    grid = [(size, scheduler, steps, "float32") for size in sizes for scheduler, steps in DP_SAMPLERS]
    if inputs == "visuomotor" and "cpu" in sizes:
        grid.append(("cpu", "DDIM", 10, "bfloat16"))  # the precision of DP's visuomotor configs
    return grid


def benchmark(args) -> list[Row]:
    rows = []
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() and not args.cpu_only else [])
    manifolds = ("euclidean",) if args.quick else ("euclidean", "sphere")
    dp_sizes = ("cpu",) if args.quick else ("paper", "cpu")
    for device in devices:
        for inputs in args.inputs:
            for manifold in manifolds:
                for solver, steps, stages, precision in rfmp_grid(inputs, manifold, args.quick):
                    torch.manual_seed(0)
                    policy = make_rfmp(inputs, manifold, device, solver, max(steps, 1), stages)
                    frame = observation(inputs, manifold, device, env_state=False)
                    timing = time_row(policy, frame, args, slow=False, precision=precision)
                    size = "mlp" if inputs == "state" else f"resnet18-{stages}"
                    rows.append(
                        Row(inputs, manifold, device, "rfmp", size, parameter_count(policy), solver,
                            steps or None, timing, precision)
                    )  # fmt: skip
                    print_progress(rows[-1])
                for size, scheduler, steps, precision in dp_grid(inputs, dp_sizes):
                    torch.manual_seed(0)
                    policy = make_diffusion(inputs, manifold, device, size, scheduler, steps)
                    frame = observation(inputs, manifold, device, env_state=True)
                    slow = device == "cpu" and (size == "paper" or steps >= 100)
                    timing = time_row(policy, frame, args, slow=slow, precision=precision)
                    rows.append(
                        Row(inputs, manifold, device, "diffusion", size, parameter_count(policy), scheduler,
                            steps, timing, precision)
                    )  # fmt: skip
                    print_progress(rows[-1])
                    del policy
    add_speedups(rows)
    return rows


def print_progress(row: Row) -> None:
    steps = row.steps if row.steps is not None else "adaptive"
    print(
        f"  {row.inputs:10s} {row.manifold:9s} {row.device:4s} {row.policy:9s} {row.size:5s} {row.sampler:8s} "
        f"{steps!s:>8s} {row.precision:8s}: median {row.timing['median_ms']:.3f} ms (n={row.timing['repeats']})",
        flush=True,
    )


def add_speedups(rows: list[Row]) -> None:
    for row in rows:
        for scheduler, steps, attribute in (("DDPM", 100, "speedup_vs_ddpm100"), ("DDIM", 10, "speedup_vs_ddim10")):
            reference = reference_row(rows, row.inputs, row.manifold, row.device, scheduler, steps)
            if reference is not None:
                setattr(row, attribute, reference.timing["median_ms"] / row.timing["median_ms"])


def reference_row(rows, inputs, manifold, device, scheduler, steps) -> Row | None:
    """The diffusion row the speed-ups refer to: the paper size if measured, else the CPU size."""
    for size in ("paper", "cpu"):
        for row in rows:
            if (row.policy, row.size, row.inputs, row.manifold, row.device, row.sampler, row.steps, row.precision) == (
                "diffusion", size, inputs, manifold, device, scheduler, steps, "float32"
            ):  # fmt: skip
                return row
    return None


def reference_size(rows: list[Row]) -> str:
    return "paper" if any(row.policy == "diffusion" and row.size == "paper" for row in rows) else "cpu"


def markdown_table(rows: list[Row]) -> str:
    size = reference_size(rows)
    header = (
        "| input | manifold | device | policy | params | precision | sampler | steps | median ms | p90 ms | n "
        f"| x vs DP-{size} DDPM-100 | x vs DP-{size} DDIM-10 |"
    )
    lines = [header, "|" + "---|" * 13]
    for row in rows:
        name = ("RFMP" if row.size == "mlp" else f"RFMP ({row.size})") if row.policy == "rfmp" else f"DP ({row.size})"
        params = f"{row.params / 1e6:.1f}M" if row.params >= 1e6 else f"{row.params / 1e3:.0f}K"
        ratios = [
            "" if ratio is None else f"{ratio:,.0f}" if ratio >= 10 else f"{ratio:.2f}"
            for ratio in (row.speedup_vs_ddpm100, row.speedup_vs_ddim10)
        ]
        lines.append(
            f"| {row.inputs} | {row.manifold} | {row.device} | {name} | {params} | {row.precision} | {row.sampler} | "
            f"{row.steps if row.steps is not None else 'adaptive'} | {row.timing['median_ms']:.3f} | "
            f"{row.timing['p90_ms']:.3f} | {row.timing['repeats']} | {ratios[0]} | {ratios[1]} |"
        )
    return "\n".join(lines)


def check_targets(rows: list[Row]) -> list[dict]:
    """The issue's inference targets, one entry per RFMP row they concern (10-step fixed solvers)."""
    targets = []
    for row in rows:
        if row.policy != "rfmp" or row.sampler not in RFMP_FIXED_SOLVERS or row.steps != 10:
            continue
        label = f"{row.inputs} {row.manifold} {row.device} RFMP ({row.size}, {row.precision}) {row.sampler}-10"
        checks = []
        if row.inputs == "state":
            if row.device == "cpu":
                checks.append(("median <= 1 ms per chunk", row.timing["median_ms"], 1.0, "<="))
            checks.append(("speed-up vs DP DDPM-100 >= 1000x", row.speedup_vs_ddpm100, 1000.0, ">="))
            checks.append(("speed-up vs DP DDIM-10 >= 100x", row.speedup_vs_ddim10, 100.0, ">="))
        else:
            checks.append(("speed-up vs visuomotor DP DDIM-10 >= 5x", row.speedup_vs_ddim10, 5.0, ">="))
        for name, value, bound, sense in checks:
            met = None if value is None else (value <= bound if sense == "<=" else value >= bound)
            targets.append({"row": label, "target": name, "value": value, "met": met})
    return targets


def environment() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "lerobot": version("lerobot"),
        "diffusers": version("diffusers"),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", type=Path, default=Path("outputs/benchmark_inference.json"), help="JSON file")
    parser.add_argument("--quick", action="store_true", help="R^2 only, two RFMP solvers, the CPU-size DP only")
    parser.add_argument("--repeats", type=int, default=50, help="timed calls per row (at most)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed calls before timing")
    parser.add_argument(
        "--slow-warmup", type=int, default=1, help="warm-up of the slow DP rows (paper size or 100 steps)"
    )
    parser.add_argument("--max-seconds", type=float, default=20.0, help="timing budget of a slow DP row")
    parser.add_argument("--min-repeats", type=int, default=3, help="timed calls of a slow DP row (at least)")
    parser.add_argument("--cpu-only", action="store_true", help="skip CUDA even when present")
    parser.add_argument(
        "--inputs", nargs="+", choices=("state", "visuomotor"), default=["state", "visuomotor"], help="rows to time"
    )
    args = parser.parse_args(argv)
    check_output_files(parser, {"--output": args.output})

    start = time.perf_counter()
    rows = benchmark(args)
    table = markdown_table(rows)
    targets = check_targets(rows)
    print("\n" + table + "\n")
    print("\nTargets:")
    for target in targets:
        value = "not measured" if target["value"] is None else f"{target['value']:,.3f}"
        verdict = {True: "met", False: "MISSED", None: "n/a"}[target["met"]]
        print(f"  {target['row']}: {target['target']}: {value} -> {verdict}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "environment": environment(),
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "weights": "freshly initialized (untrained), torch.manual_seed(0) per row",
        "rows": [row.__dict__ for row in rows],
        "targets": targets,
        "markdown": table,
        "wall_s": time.perf_counter() - start,
    }
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nWrote {args.output} ({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
