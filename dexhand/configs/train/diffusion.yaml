# `dexhand train --preset diffusion`: LeRobot's Diffusion Policy on an image dataset.
# Needs images or observation.environment_state, and the `diffusers` package
# (pip install 'lerobot[diffusion]'). Offline: pretrained_backbone_weights=null. Native:
#   lerobot-train --policy.type=diffusion --policy.pretrained_backbone_weights=null \
#     --policy.push_to_hub=false --dataset.repo_id=local/NAME --dataset.root=datasets/NAME \
#     --steps=50000 --batch_size=32 --wandb.enable=false --output_dir=outputs/train/NAME_diffusion
# Multi-GPU: `accelerate launch --multi_gpu --num_processes=N $(which lerobot-train) ...`.
policy.type: diffusion
policy.pretrained_backbone_weights: null
policy.push_to_hub: false
steps: 50000
batch_size: 32
num_workers: 2
log_freq: 200
save_freq: 10000
env_eval_freq: 0
wandb.enable: false
