# The tiny test model with T_o = 2 (velocity is visible), for the trainer tests on synthetic play.
joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
action_dim: 8
state_dim: 8
horizon: 16
obs_horizon: 2
action_horizon: 8
dt_s: 0.1
cameras:
  - {name: front, height: 16, width: 16}
vision: {backbone: small, base_channels: 8, feature_dim: 8, group_norm_groups: 4}
language:
  embedding_dim: 384
  hidden_dim: 64
  goal_dim: 16
  vq: {enabled: true, codebook_size: 32, beta: 0.5}
unet:
  down_dims: [32, 64, 128]
  kernel_size: 5
  group_norm_groups: 8
  timestep_embed_dim: 32
  quantised_fraction: 0.25
  vq: {enabled: true, codebook_size: 64, beta: 0.5}
diffusion: {beta_schedule: squaredcos_cap_v2, train_steps: 50, sampler: ddim, inference_steps: 10}
