# playfusion train --config config/train/kitchen_play_lmp.yaml: the Play-LMP baseline of the skills comparison (docs/results.md
# "Skills"): the same play, model preset (encoders, quantised language goal), steps and batch as config/train/kitchen.yaml.
# Play-LMP (Lynch et al. 2019): plan recognition (bidirectional GRU) and proposal, beta-KL, an MLP decoder.
# Data: launch_scripts/kitchen_data.sh 200 (generation and import to .cache/datasets/kitchen_200).
# Resumable: `playfusion train --resume runs/kitchen_play_lmp`. Fields: src/train/config.rs, src/model/baselines/settings.rs.
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_play_lmp
policy: play_lmp
play_lmp: {latent_dim: 32, hidden_dim: 512, recognition_dim: 128, beta: 0.01}
steps: 24000
batch_size: 64
seed: 0
optimizer: {learning_rate: 1.0e-3, beta1: 0.95, beta2: 0.999, weight_decay: 1.0e-6, warmup_steps: 300, grad_clip_norm: 1.0}
ema: {enabled: true, power: 0.75, max_decay: 0.9999}
validation:
  fraction: 0.05                     # 10 of the 200 recordings held out
  every_steps: 3000
  windows: 64
augmentation: {random_shift_px: 2}
checkpoint_every_steps: 3000
log_every_steps: 50
prefetch_batches: 4
