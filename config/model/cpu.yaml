# PlayFusion, CPU preset: the paper's architecture scaled to train and serve on a 2-core CPU.
# Every field is documented in src/model/config.rs and docs/model.md ("Model configuration").
# Action = 7 arm joint position targets (rad) + gripper width (m), at dt_s.
joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
action_dim: 8          # 7 joints + gripper
state_dim: 8           # measured joint positions + gripper width
horizon: 16            # H, actions per chunk (divisible by 2^(levels-1) = 4)
obs_horizon: 2         # T_o, observation frames
action_horizon: 8      # T_a, actions executed before re-planning
dt_s: 0.1              # policy period (10 Hz)
cameras:
  - {name: front, height: 96, width: 96}
vision:
  backbone: small      # 3 strided residual stages with GroupNorm
  base_channels: 16
  feature_dim: 64
  group_norm_groups: 8
language:
  embedding_dim: 384   # all-MiniLM-L6-v2
  hidden_dim: 128
  goal_dim: 32         # phi_l(z_l) and language-codebook vector size
  vq: {enabled: true, codebook_size: 256, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
unet:
  down_dims: [64, 128, 256]
  kernel_size: 5
  group_norm_groups: 8
  timestep_embed_dim: 64
  quantised_fraction: 0.25   # paper's best: quantise 25 % of the bottleneck channels
  vq: {enabled: true, codebook_size: 512, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
diffusion:
  beta_schedule: squaredcos_cap_v2
  train_steps: 50      # N (paper)
  beta_start: 0.0001   # linear schedule only
  beta_end: 0.02
  clip_sample: true
  clip_sample_range: 1.0
  sampler: ddim        # serving default
  inference_steps: 10  # K
