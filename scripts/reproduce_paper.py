"""Reproduce the RFMP paper's experiments (Tables I-IV, Figs. 1, 2, 3 and 5) with RFMP and LeRobot's diffusion
policy; the pipeline is `experiments.reproduction`, the results are in docs/reproduction.md.

    python scripts/reproduce_paper.py --output-dir outputs/paper            # everything (hours on a 2-core CPU)
    python scripts/reproduce_paper.py --output-dir outputs/paper --experiments trajectory --seeds 0
    python scripts/reproduce_paper.py --output-dir outputs/paper_quick --quick   # a few minutes, tiny budgets

A finished run keeps its `result.json` and is not redone, so an interrupted reproduction resumes where it stopped.
`--page docs/poses.md` (with `--experiments poses`) also writes the tables into the page's measured section, and
`--from-results OUTPUT_DIR/results.json --page docs/poses.md` writes it from an earlier run without running.
The same command runs on a GPU machine with `--device cuda`.
"""

from experiments.reproduction import main

if __name__ == "__main__":
    main()
