# PlayFusion, paper preset: the appendix hyperparameter table, Franka Kitchen column
# (codebook 2048, U-Net and language discretisation weights 0.5, T_o 1, 384 language features,
# 50 diffusion steps, squaredcos_cap_v2, timestep embedding 256), with diffusion_policy's U-Net
# (down_dims 256/512/1024, kernel 5) and a ResNet-18 with GroupNorm trained from scratch.
# The table's "action horizon" 64 is read as the predicted horizon H; the executed part T_a is 20 % of
# it, which the paper's design-choice study found best. Learning rate 2.5e-4 and batch 32 belong to
# the trainer's config (config/train/).
joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
action_dim: 8
state_dim: 8
horizon: 64
obs_horizon: 1
action_horizon: 13
dt_s: 0.08
cameras:
  - {name: front, height: 96, width: 96}
vision:
  backbone: resnet18
  base_channels: 64
  feature_dim: 512
  group_norm_groups: 4
language:
  embedding_dim: 384
  hidden_dim: 256
  goal_dim: 64
  vq: {enabled: true, codebook_size: 2048, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
unet:
  down_dims: [256, 512, 1024]
  kernel_size: 5
  group_norm_groups: 8
  timestep_embed_dim: 256
  quantised_fraction: 0.25
  vq: {enabled: true, codebook_size: 2048, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
diffusion:
  beta_schedule: squaredcos_cap_v2
  train_steps: 50
  beta_start: 0.0001
  beta_end: 0.02
  clip_sample: true
  clip_sample_range: 1.0
  sampler: ddim
  inference_steps: 10
