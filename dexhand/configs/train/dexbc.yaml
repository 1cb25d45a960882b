# `dexhand train --preset dexbc`: the project's BC policy (CPU, minutes). It uses every input
# the dataset has: joint state, environment state, and each camera (observation.images.*)
# through its own small CNN (about 61k parameters; evaluate such a policy in the env with
# --env.obs_type=pixels_agent_pos). Without a camera it is the state-only MLP.
# Keys are lerobot-train options (without the leading --); anything given after `--` on the
# dexhand command line overrides them. Native equivalent:
#   lerobot-train --policy.type=dexbc --policy.push_to_hub=false --dataset.repo_id=local/NAME \
#     --dataset.root=datasets/NAME --steps=3000 --batch_size=64 --num_workers=0 \
#     --wandb.enable=false --output_dir=outputs/train/NAME_dexbc
policy.type: dexbc
policy.device: cpu
policy.push_to_hub: false
steps: 3000
batch_size: 64
# The loader runs in the training process (num_workers: 0): on a CPU a worker process competes
# with the update's threads; measured on 2 cores: dexbc 0.13 vs 0.85 s per step with one
# worker, ACT 0.43 vs 0.56 (same losses). On a GPU pass --num_workers=4.
num_workers: 0
log_freq: 250
save_freq: 3000
env_eval_freq: 0
wandb.enable: false
