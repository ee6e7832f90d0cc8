# The GCBC baseline on the CPU preset: config/train/cpu.yaml with `policy: gcbc` (same data, encoders,
# optimiser, schedule and validation, so the two runs' held-out errors compare directly).
model: ../model/cpu.yaml
dataset: ../../.cache/datasets/play
out_dir: ../../runs/cpu_gcbc
policy: gcbc
gcbc_hidden_dim: 512
steps: 20000
batch_size: 32
