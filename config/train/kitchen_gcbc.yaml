# playfusion train --config config/train/kitchen_gcbc.yaml: the GCBC baseline of the skills comparison (docs/results.md
# "Skills"): the same play, model preset (encoders), steps and batch as config/train/kitchen.yaml.
# Data: `python -m kitchen generate --episodes 200 --image-size 32 --seed 0 --workers 2 --out .cache/play/kitchen_200`
# (run in tests/harness; launch_scripts/kitchen_data.sh does it and the import), imported to
# .cache/datasets/kitchen_200. Resumable: `playfusion train --resume runs/kitchen`. Fields: src/train/config.rs.
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_gcbc
policy: gcbc                         # the baseline: same encoders and condition g, an MLP regressing the chunk (MSE)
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
