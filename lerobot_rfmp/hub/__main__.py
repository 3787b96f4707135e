"""`python -m lerobot_rfmp.hub`: the same as `lerobot-rfmp-push-eval-results`."""

from lerobot_rfmp.hub.eval_results import main

main()
