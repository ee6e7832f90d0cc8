# playfusion train --config config/train/kitchen_lerobot.yaml: the kitchen policy's recipe (config/train/kitchen.yaml)
# on the same play after a trip through LeRobot's format (docs/lerobot.md "A policy from a LeRobot import"):
#   playfusion dataset export --config .cache/play/kitchen_200/dataset.yaml --lerobot .cache/lerobot/kitchen_200
#   playfusion dataset import --lerobot .cache/lerobot/kitchen_200 --out .cache/datasets/kitchen_200_lerobot
#   playfusion --threads 1 train --config config/train/kitchen_lerobot.yaml --stop-after 12000
# Resumable: `playfusion train --resume runs/kitchen_lerobot`. Fields: src/train/config.rs.
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200_lerobot
out_dir: ../../runs/kitchen_lerobot
policy: playfusion
gcbc_hidden_dim: 512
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
