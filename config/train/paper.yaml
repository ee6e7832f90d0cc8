# playfusion train --config config/train/paper.yaml  (docs/training.md "Training"). Paths are relative to this file.
# Every field is documented in src/train/config.rs; defaults are shown.
model: ../model/paper.yaml           # the paper-scale network (ResNet-18, codebooks of 2048)
dataset: ../../.cache/datasets/play  # folder written by `playfusion dataset import --out`
out_dir: ../../runs/paper            # checkpoints/, train_state.safetensors, metrics.csv, training.png
policy: playfusion                   # playfusion | gcbc (the baseline: same encoders, MSE regression)
gcbc_hidden_dim: 512                 # GCBC head width
steps: 100000
batch_size: 32                       # paper: 32 (Franka Kitchen, CALVIN)
seed: 0                              # model init, split, batches, noise, augmentation
optimizer:
  learning_rate: 2.5e-4              # paper: 2.5e-4 Franka Kitchen / real world, 1e-4 CALVIN
  beta1: 0.95
  beta2: 0.999
  weight_decay: 1.0e-6
  warmup_steps: 500                  # linear warm-up, then cosine decay to 0 at `steps`
  grad_clip_norm: 1.0                # global L2 norm; 0 disables
ema: {enabled: true, power: 0.75, max_decay: 0.9999}   # decay = 1 - (1 + step)^-power; checkpoints hold EMA weights
validation:
  fraction: 0.1                      # recordings held out (whole recordings, at least one if there are two)
  recordings: []                     # or name them (episode names = bag names); overrides fraction
  every_steps: 500
  windows: 64                        # held-out windows scored: action loss and open-loop RMS error
augmentation: {random_shift_px: 4}   # random image shift (edge-padded crop), same for the T_o frames
ablation:                            # paper Table 3 and appendix; null keeps the model preset's value
  unet_vq: null                      # false: no U-Net discretisation
  language_vq: null                  # false: no language discretisation
  unet_codebook_size: null
  language_codebook_size: null
  quantised_fraction: null           # share of U-Net bottleneck channels quantised (0.25 / 0.5 / 1.0)
  diffusion_train_steps: null        # N
checkpoint_every_steps: 1000         # plus checkpoints/last and checkpoints/best (lowest held-out RMS)
log_every_steps: 10                  # one metrics.csv row
prefetch_batches: 2                  # batches assembled ahead on the loader thread
