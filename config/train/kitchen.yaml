# playfusion train --config config/train/kitchen.yaml: the bundled kitchen policy (docs/results.md "Skills").
# Data: `python -m kitchen generate --episodes 200 --image-size 32 --seed 0 --workers 2 --out .cache/play/kitchen_200`
# (run in tests/harness; launch_scripts/kitchen_data.sh does it and the import), imported to
# .cache/datasets/kitchen_200. Resumable: `playfusion train --resume runs/kitchen`. Fields: src/train/config.rs.
# The bundled policy was trained in two legs (docs/results.md "Skills"): this config to step 21 027 (the first leg
# stopped there), then extended with a warm restart of the cosine to 45 000 steps:
#   playfusion --threads 1 train --config config/train/kitchen.yaml --stop-after 21027
#   playfusion --threads 1 train --resume runs/kitchen --steps 45000
# Every batch and noise draw comes from (seed, step), so these two commands repeat the recipe (bit-exact with the same build).
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen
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
