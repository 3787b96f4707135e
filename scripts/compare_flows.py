"""RFMP against Stable RFMP on LASA S on S^2 at 1, 2, 5 and 10 function evaluations (`experiments.flow_comparison`).

Usage: `python scripts/compare_flows.py --steps 1500` trains both flows with `lerobot-train`, evaluates them with
`lerobot-eval` and the experiment's own rollouts, and writes `outputs/srfmp/results.json` and `docs/srfmp.md`. A step
whose output exists is skipped, so an interrupted run resumes.
"""

from experiments.flow_comparison import main

if __name__ == "__main__":
    main()
