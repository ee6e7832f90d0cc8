# playfusion train --config config/train/kitchen_cbet.yaml: the C-BeT baseline of the skills comparison (docs/results.md
# "Skills"): the same play, model preset (encoders, quantised language goal), steps and batch as config/train/kitchen.yaml.
# C-BeT (Cui et al. 2022): k-means action bins, a causal transformer over the condition and the chunk's earlier steps, focal loss + offsets.
# Data: launch_scripts/kitchen_data.sh 200 (generation and import to .cache/datasets/kitchen_200).
# Resumable: `playfusion train --resume runs/kitchen_cbet`. Fields: src/train/config.rs, src/model/baselines/settings.rs.
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_cbet
policy: cbet
cbet: {bins: 64, kmeans_iterations: 30, width: 128, layers: 2, heads: 4, focal_gamma: 2.0, offset_loss_weight: 10.0, temperature: 1.0}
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
