"""One replan of RFMP at batch size 1: its sampler against the reference path and LeRobot's diffusion policy at the
CPU size with DDIM-10, on the R^2, S^2, pose and MetaWorld state sizes, timed in turns in one process
(`experiments.inference_benchmark`).

Usage:
    OMP_NUM_THREADS=1 python scripts/benchmark_inference.py --output outputs/benchmark_inference.json \\
        --docs docs/benchmark.md
    python scripts/benchmark_inference.py --rounds 5 --measurements 1 --no-diffusion   # a check, seconds
"""

from experiments.inference_benchmark import main

if __name__ == "__main__":
    main()
