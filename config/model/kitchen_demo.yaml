# The demo policy (launch_scripts/demo.sh, config/train/demo.yaml) and the replay tests: a small PlayFusion
# for the bundled Franka Kitchen play (tests/data/kitchen_play: Panda joints, 32x32 camera). Trains in minutes
# on 2 CPU cores; fields as in config/model/cpu.yaml.
joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
action_dim: 8
state_dim: 8
horizon: 16
obs_horizon: 2
action_horizon: 8
dt_s: 0.1
cameras:
  - {name: front, height: 32, width: 32}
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
