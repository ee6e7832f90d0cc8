# playfusion distill --config config/distill/kitchen.yaml: the bundled kitchen consistency student
# (config/policies/kitchen_consistency.safetensors; docs/distillation.md), distilled from the bundled
# kitchen policy on the play it was trained on:
#   playfusion --threads 2 distill --config config/distill/kitchen.yaml
# Resumable: `playfusion distill --resume runs/kitchen_consistency`.
# This is the first stage, 20000 updates. The bundled student had a second: the run resumed to 26000
# updates with `unrolled_chain_weight` set to 1.0 in runs/kitchen_consistency/train_config.yaml
# (`playfusion distill --resume runs/kitchen_consistency --steps 26000`).
# Fields: src/train/config.rs and src/train/distillation.rs.
model: ../model/kitchen.yaml               # the teacher's model config (checked against the teacher's file)
dataset: ../../.cache/datasets/kitchen_200
out_dir: ../../runs/kitchen_consistency
policy: consistency
consistency:
  teacher: ../policies/kitchen.safetensors
  discretisation_steps: 10                 # the grid: the teacher's DDIM-10 timesteps 45, 40, ..., 0, then the clean chunk
  target: teacher_trajectory               # every point of the teacher's DDIM-10 trajectories from the initial noise, pulled to its end | next_step (eq. 7) | trajectory_end
  chain_points: true                       # also the points the student's own chain reaches, pulled to the same end
  unrolled_chain_weight: 0.0               # the first stage; 1.0 in the second: the served chain sampled end to end with gradients, its chunk pulled to the same end
  dsm_weight: 0.0                          # the consistency loss alone
  sampling:
    chain_timesteps: [45, 10, 5]           # 1 step: 45; 2 steps: 45 then 10; 3 steps: 45, 10, 5
    steps: 2                               # what serve uses unless told otherwise
    initial_noise_scale: 1.0               # the teacher's prior
    renoise: deterministic                 # chain by the last epsilon (a DDIM jump), where the student was trained | fresh
    parameterisation: epsilon              # the output read as epsilon, the teacher's reading | v (no amplification where the chain starts) | sample
steps: 20000
batch_size: 96                             # ceil(96 / 10) = 10 teacher trajectories a batch: 100 trajectory points and 20 chain points
seed: 0
optimizer: {learning_rate: 2.0e-4, beta1: 0.95, beta2: 0.999, weight_decay: 1.0e-6, warmup_steps: 100, grad_clip_norm: 1.0}
ema: {enabled: true, power: 0.75, max_decay: 0.9999}
validation:
  fraction: 0.05                           # the teacher's 10 held-out recordings (same seed and fraction)
  every_steps: 1000
  windows: 64
augmentation: {random_shift_px: 2}
checkpoint_every_steps: 1000
log_every_steps: 50
prefetch_batches: 4
