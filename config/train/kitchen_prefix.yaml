# playfusion train --config config/train/kitchen_prefix.yaml: the training-time variant of real-time
# chunking (config/model/kitchen_prefix.yaml: diffusion.prefix_conditioning 0.5) on the bundled kitchen
# policy's data, seed, optimiser and batch (config/train/kitchen.yaml), trained the way the bundled policy
# was, so the real-time chunking table (docs/realtime-chunking.md) compares it with inference-time inpainting at the same
# budget: `--stop-after 21027`, then `train --resume runs/kitchen_prefix --steps 45000` (the second leg
# re-spreads the cosine decay over the new total). About 110 min at --threads 1 on a quiet 2-core machine.
model: ../model/kitchen_prefix.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_prefix
policy: playfusion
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
