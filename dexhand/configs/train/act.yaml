# `dexhand train --preset act`: LeRobot's ACT from images + joint state (record with a camera,
# e.g. `dexhand record ... -- --robot.camera=front`; ACT needs images or
# observation.environment_state besides the joint state). Offline: the ResNet-18 backbone is
# trained from scratch (pretrained_backbone_weights=null, nothing is downloaded), so its lr is
# the transformer's (1e-4) instead of ACT's fine-tuning 1e-5. Sizes are cut for a CPU: a 256-wide
# transformer, 2 encoder layers (ACT: 512, 4) and chunks of 30 steps (1 s at 30 Hz).
# Native equivalent:
#   lerobot-train --policy.type=act --policy.pretrained_backbone_weights=null \
#     --policy.push_to_hub=false --dataset.repo_id=local/NAME --dataset.root=datasets/NAME \
#     --steps=5000 --batch_size=8 --wandb.enable=false --output_dir=outputs/train/NAME_act
# On a GPU add --policy.device=cuda (and larger sizes/steps if wanted). Several GPUs:
#   accelerate launch --multi_gpu --num_processes=N $(which lerobot-train) <the same options>.
policy.type: act
policy.pretrained_backbone_weights: null
policy.push_to_hub: false
policy.chunk_size: 30
policy.n_action_steps: 30
policy.dim_model: 256
policy.n_heads: 4
policy.dim_feedforward: 1024
policy.n_encoder_layers: 2
policy.n_decoder_layers: 1
policy.n_vae_encoder_layers: 2
policy.optimizer_lr: 1.0e-4
policy.optimizer_lr_backbone: 1.0e-4
steps: 5000
batch_size: 8
# The loader runs in the training process (num_workers: 0): on a CPU a worker process competes
# with the update's threads; measured on 2 cores: dexbc 0.13 vs 0.85 s per step with one
# worker, ACT 0.43 vs 0.56 (same losses). On a GPU pass --num_workers=4.
num_workers: 0
log_freq: 200
save_freq: 5000
env_eval_freq: 0
wandb.enable: false
