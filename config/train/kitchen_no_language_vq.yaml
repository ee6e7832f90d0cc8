# playfusion train --config config/train/kitchen_no_language_vq.yaml: the paper's "no discretization of
# language" ablation of the bundled kitchen policy (docs/results.md "Skills", comparison table). Identical to
# config/train/kitchen.yaml (same data, seed, optimiser, batch) except the language VQ is off and the run
# stops at 12000 steps, the budget at which all four methods of the table are compared.
# Resumable: `playfusion train --resume runs/kitchen_no_language_vq`. Fields: src/train/config.rs.
model: ../model/kitchen.yaml
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_no_language_vq
policy: playfusion
steps: 12000
batch_size: 64
seed: 0
optimizer: {learning_rate: 1.0e-3, beta1: 0.95, beta2: 0.999, weight_decay: 1.0e-6, warmup_steps: 300, grad_clip_norm: 1.0}
ema: {enabled: true, power: 0.75, max_decay: 0.9999}
validation:
  fraction: 0.05                     # 10 of the 200 recordings held out
  every_steps: 3000
  windows: 64
augmentation: {random_shift_px: 2}
ablation: {language_vq: false}
checkpoint_every_steps: 3000
log_every_steps: 50
prefetch_batches: 4
