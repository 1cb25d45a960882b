# `dexhand train --preset diffusion`: LeRobot's Diffusion Policy from images + joint state.
# Needs images or observation.environment_state, and the `diffusers` package
# (pip install 'lerobot[diffusion]'). Offline: the ResNet-18 is trained from scratch
# (pretrained_backbone_weights=null) with GroupNorm (batch norm is poor at small batches).
# Sizes are cut for a CPU: a U-Net of 64-128-256 channels (the paper's 512-1024-2048), a
# 16-step horizon from 2 observations, 8 actions executed per inference, and DDIM with 10
# denoising steps at inference (DDPM's 100 make evaluation 10x slower). Images are resized to
# the cameras' 96x128 and randomly cropped to 90 % in training (a shift augmentation).
# Measured on 2 shared cores: about 0.5 s per step at batch 8 (ACT: about 0.3 s at batch 8).
# Native equivalent:
#   lerobot-train --policy.type=diffusion --policy.pretrained_backbone_weights=null \
#     --policy.use_group_norm=true --policy.push_to_hub=false --dataset.repo_id=local/NAME \
#     --dataset.root=datasets/NAME --steps=5000 --batch_size=16 --wandb.enable=false \
#     --output_dir=outputs/train/NAME_diffusion   (plus the sizes below)
# Multi-GPU: `accelerate launch --multi_gpu --num_processes=N $(which lerobot-train) ...`.
policy.type: diffusion
policy.pretrained_backbone_weights: null
policy.use_group_norm: true
policy.push_to_hub: false
policy.resize_shape: [96, 128]
policy.crop_ratio: 0.9
policy.n_obs_steps: 2
policy.horizon: 16
policy.n_action_steps: 8
policy.drop_n_last_frames: 7
policy.down_dims: [64, 128, 256]
policy.diffusion_step_embed_dim: 64
policy.noise_scheduler_type: DDIM
policy.num_inference_steps: 10
policy.scheduler_warmup_steps: 100
steps: 5000
batch_size: 16
# The loader runs in the training process (num_workers: 0): on a CPU a worker process competes
# with the update's threads; measured on 2 cores: dexbc 0.13 vs 0.85 s per step with one
# worker, ACT 0.43 vs 0.56 (same losses). On a GPU pass --num_workers=4.
num_workers: 0
log_freq: 200
save_freq: 5000
env_eval_freq: 0
wandb.enable: false
