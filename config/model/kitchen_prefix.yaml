# The bundled kitchen policy's model (config/model/kitchen.yaml) with training-time prefix conditioning:
# half the training chunks get their first d steps (d uniform in 1..=H/2) clean and the loss on the rest
# only, the training-time variant of real-time chunking (docs/realtime-chunking.md "Real-time chunking"). Every other field
# is the bundled policy's, so the two compare one change.
joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
action_dim: 8
state_dim: 8
horizon: 16            # H: 1.6 s of actions at dt 0.1
obs_horizon: 2         # T_o
action_horizon: 8      # T_a: 0.8 s executed before re-planning
dt_s: 0.1
cameras:
  - {name: front, height: 32, width: 32}
vision: {backbone: small, base_channels: 16, feature_dim: 32, group_norm_groups: 8}
language:
  embedding_dim: 384
  hidden_dim: 128
  goal_dim: 32
  vq: {enabled: true, codebook_size: 64, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
unet:
  down_dims: [32, 64, 128]
  kernel_size: 5
  group_norm_groups: 8
  timestep_embed_dim: 32
  quantised_fraction: 0.25
  vq: {enabled: true, codebook_size: 256, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
diffusion: {beta_schedule: squaredcos_cap_v2, train_steps: 50, sampler: ddim, inference_steps: 10, prefix_conditioning: 0.5}
