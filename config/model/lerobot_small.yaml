# LeRobot's DiffusionPolicy at its small U-Net, for the side-by-side benchmark (launch_scripts/bench.sh,
# docs/benchmarks.md "Benchmarks"): one 96x96 camera, ResNet-18 with GroupNorm, T_o 2, H 16, U-Net (64, 128, 256),
# DDIM 10 over 100 training steps. Not a training preset: the language and VQ parts are PlayFusion's own
# and add a few small operators that LeRobot does not have.
joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
action_dim: 8
state_dim: 8
horizon: 16
obs_horizon: 2
action_horizon: 8
dt_s: 0.1
cameras:
  - {name: front, height: 96, width: 96}
vision: {backbone: resnet18, base_channels: 64, feature_dim: 64, group_norm_groups: 8}
language:
  embedding_dim: 384
  hidden_dim: 128
  goal_dim: 32
  vq: {enabled: true, codebook_size: 256, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
unet:
  down_dims: [64, 128, 256]
  kernel_size: 5
  group_norm_groups: 8
  timestep_embed_dim: 64
  quantised_fraction: 0.25
  vq: {enabled: true, codebook_size: 512, beta: 0.5, dead_code_threshold: 0.01, reseed_every_steps: 100}
diffusion: {beta_schedule: squaredcos_cap_v2, train_steps: 100, sampler: ddim, inference_steps: 10}
