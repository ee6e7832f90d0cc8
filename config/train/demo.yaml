# playfusion train --config config/train/demo.yaml: the demo policy (launch_scripts/demo.sh) and the replay
# tests' policy, trained on the bundled Franka Kitchen play (tests/data/kitchen_play, imported by demo.sh to
# .cache/datasets/kitchen_play). About 100 s on 2 CPU cores; a demonstration of the
# pipeline, not a capable policy (config/train/cpu.yaml and paper.yaml are those). Fields: src/train/config.rs.
model: ../model/kitchen_demo.yaml
dataset: ../../.cache/datasets/kitchen_play
out_dir: ../../runs/demo
policy: playfusion
steps: 1200
batch_size: 64
seed: 0
optimizer: {learning_rate: 3.0e-3, beta1: 0.95, beta2: 0.999, weight_decay: 1.0e-6, warmup_steps: 50, grad_clip_norm: 1.0}
ema: {enabled: true, power: 0.75, max_decay: 0.9999}
validation:
  recordings: [kitchen_0003]         # held out: the recording the demo and the replay tests play back
  every_steps: 300
  windows: 48
augmentation: {random_shift_px: 2}
checkpoint_every_steps: 1200
log_every_steps: 20
prefetch_batches: 2
