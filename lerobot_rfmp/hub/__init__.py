"""RFMP on the Hugging Face Hub.

LeRobot does the uploads: `lerobot-train ... --policy.repo_id=USER/NAME` pushes the checkpoint, its train config, the
model card of `model_card.policy_model_card` (through `RFMPPolicy.generate_model_card`) and both processors at the end of
training, and `lerobot-rfmp-convert-lasa ... --push-to-hub` pushes a converted dataset with
`LeRobotDataset.push_to_hub` and the card text of `lerobot_rfmp.lasa.dataset_card.lasa_dataset_card_kwargs`. `eval_results.push_eval_results` (the command `lerobot-rfmp-push-eval-results`) adds the results of
a `lerobot-eval` run to the card of a pushed policy.

Loading: `RFMPPolicy.from_pretrained("USER/NAME")` after `import lerobot_rfmp`, and `lerobot-eval
--policy.path=USER/NAME`, which imports the installed plugin itself.
"""
