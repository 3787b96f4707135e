"""Training cost of RFMP's image encoder per 48x48 frame: each `image_encoder_stages` in float32 and bfloat16.

    OMP_NUM_THREADS=1 python scripts/profile_image_encoder.py --output outputs/profile_image_encoder.json

Times forward + backward + Adam of `lerobot_rfmp.policy.vision.ImageEncoder` (GroupNorm ResNet-18 trunk, spatial-softmax
keypoints, linear head) at one batch size, side by side in one run, and prints a table (ms per image, medians of
the timed repetitions after a warm-up).
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from experiments.commands import check_output_files
from lerobot_rfmp.policy.vision import ImageEncoder


def time_update(encoder: ImageEncoder, images: torch.Tensor, bfloat16: bool, repeats: int) -> float:
    """Median seconds of one forward + backward + Adam step on `images`."""
    optimizer = torch.optim.Adam(encoder.parameters())
    times = []
    for _ in range(repeats + 1):  # the first one warms up
        start = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bfloat16):
            loss = encoder(images).square().mean()
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=Path("outputs/profile_image_encoder.json"))
    args = parser.parse_args(argv)
    check_output_files(parser, {"--output": args.output})
    torch.manual_seed(0)
    images = torch.rand(args.batch_size, 3, 48, 48)
    rows = []
    for stages in (4, 3, 2, 1):
        encoder = ImageEncoder((3, 48, 48), num_keypoints=32, feature_dim=64, stages=stages)
        map_shape = tuple(encoder.trunk(images[:1]).shape[1:])
        for bfloat16 in (False, True):
            seconds = time_update(encoder, images, bfloat16, args.repeats)
            rows.append(
                {
                    "stages": stages,
                    "map": map_shape,
                    "precision": "bfloat16" if bfloat16 else "float32",
                    "ms_per_image": 1e3 * seconds / args.batch_size,
                }
            )
            print(f"stages {stages} {map_shape} {rows[-1]['precision']:8s}: {rows[-1]['ms_per_image']:.2f} ms/image")
    print("\n| stages | last map | precision | ms per image |\n|---|---|---|---|")
    for row in rows:
        print(f"| {row['stages']} | {row['map']} | {row['precision']} | {row['ms_per_image']:.2f} |")
    settings = {"batch_size": args.batch_size, "repeats": args.repeats, "threads": torch.get_num_threads()}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"settings": settings, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
