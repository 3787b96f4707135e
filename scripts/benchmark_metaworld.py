r"""RFMP against LeRobot's diffusion policy on MetaWorld tasks from MetaWorld's scripted experts (state-based), and
Stable RFMP (`--policies srfmp`): record, train, evaluate and time each policy per task (`experiments.metaworld`).

    OMP_NUM_THREADS=1 python scripts/benchmark_metaworld.py --output-dir outputs/metaworld/bench --tasks reach-v3
    OMP_NUM_THREADS=1 python scripts/benchmark_metaworld.py --output-dir outputs/metaworld/mt10_srfmp \
        --policies srfmp --page docs/metaworld.md
"""

from experiments.metaworld import main

if __name__ == "__main__":
    main()
