"""The project's experiment pipelines: the main job (`scripts/run_main_job.py`) and the paper's reproduction
(`scripts/reproduce_paper.py`), which train with `lerobot-train` and evaluate closed-loop rollouts.

Modules: `commands` (running LeRobot's CLIs), `definitions` (the experiments and their training commands),
`evaluation` (rollouts and their metrics), `summary`, `tables` and `figures` (the reports), `main_job` and
`reproduction` (the two pipelines and their command lines).
"""
