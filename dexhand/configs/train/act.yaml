# `dexhand train --preset act`: LeRobot's ACT on an image dataset (record with a camera, e.g.
# `dexhand record ... -- --robot.camera=front`). ACT needs images or
# observation.environment_state besides the joint state. Offline, the ResNet backbone cannot be
# downloaded: train it from scratch (pretrained_backbone_weights=null). About 1 s/step at
# batch 4 on a 2-core CPU; use a GPU (policy.device=cuda) for real runs. Native equivalent:
#   lerobot-train --policy.type=act --policy.pretrained_backbone_weights=null \
#     --policy.push_to_hub=false --dataset.repo_id=local/NAME --dataset.root=datasets/NAME \
#     --steps=20000 --batch_size=8 --wandb.enable=false --output_dir=outputs/train/NAME_act
# Several GPUs or machines: `accelerate launch --multi_gpu --num_processes=N \
#   $(which lerobot-train) <the same options>` (lerobot-train is accelerate-aware).
policy.type: act
policy.pretrained_backbone_weights: null
policy.push_to_hub: false
policy.chunk_size: 30
policy.n_action_steps: 30
steps: 20000
batch_size: 8
num_workers: 2
log_freq: 200
save_freq: 5000
env_eval_freq: 0
wandb.enable: false
