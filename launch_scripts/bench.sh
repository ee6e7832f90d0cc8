#!/usr/bin/env bash
# The README's benchmark tables: Rust (playfusion bench, bench-language, train, dataset import) and the
# PyTorch-eager reference of the same networks (tests/harness/reference_bench.py), in one run on this
# machine, then the running node (bench_node.py). JSON in .cache/bench/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
mkdir -p .cache/bench
for preset in cpu paper; do
  iters=10; [ "$preset" = paper ] && iters=3
  ./target/release/playfusion bench --model "config/model/$preset.yaml" --train-iters "$iters" --sample-iters "$iters" --json > ".cache/bench/policy_$preset.json"
done
./target/release/playfusion bench-language --json > .cache/bench/language.json
python tests/harness/reference_bench.py --model config/model/cpu.yaml > .cache/bench/reference_pytorch.json
python tests/harness/bench_train.py > .cache/bench/train.txt
python tests/harness/bench_node.py 2>/dev/null | grep -E '^(\||reference)' > .cache/bench/node_table.md
python - <<'PY'
import json
r = {k: json.load(open(f".cache/bench/{k}.json")) for k in ["policy_cpu", "policy_paper", "language", "reference_pytorch"]}
ref = r["reference_pytorch"]
print("| what | playfusion (Rust, tch) | PyTorch eager, same network | ratio |")
print("|---|---|---|---|")
for p in ["cpu", "paper"]:
    b = r[f"policy_{p}"]
    print(f"| {p}: train step, batch {b['train_batch']} | {b['train_step_ms_median']:.0f} ms | | |")
    extra = p == "cpu"
    for key, refkey, label in [("ddim_chunk_ms_median", "ddim10_chunk_ms_median", f"DDIM {b['ddim_steps']}"), ("ddpm_chunk_ms_median", "ddpm50_chunk_ms_median", f"DDPM {b['ddpm_steps']}")]:
        rr = ref["policy"][refkey] if extra else None
        print(f"| {p}: one chunk, {label} | {b[key]:.1f} ms | {f'{rr:.1f} ms' if rr else ''} | {f'{rr / b[key]:.2f}x' if rr else ''} |")
    print(f"| {p}: peak resident memory | {b['peak_rss_mib']:.0f} MiB ({b['parameters'] / 1e6:.1f} M parameters) | | |")
l, rl = r["language"], ref["language"]
print(f"| MiniLM: one instruction | {l['single_ms_median']:.2f} ms | {rl['single_ms_median']:.2f} ms | {rl['single_ms_median'] / l['single_ms_median']:.2f}x |")
print(f"| MiniLM: batch of 64 | {l['batch_ms_median']:.1f} ms ({l['batch_sentences_per_s']:.0f}/s) | {rl['batch64_ms_median']:.1f} ms ({rl['batch64_sentences_per_s']:.0f}/s) | {rl['batch64_ms_median'] / l['batch_ms_median']:.2f}x |")
PY
grep '^|' .cache/bench/train.txt
cat .cache/bench/node_table.md
