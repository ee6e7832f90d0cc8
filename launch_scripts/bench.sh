#!/usr/bin/env bash
# The benchmark tables of docs/benchmarks.md: Rust (playfusion bench, bench-language, train, dataset import) and the
# PyTorch-eager reference of the same networks (tests/harness/reference_bench.py), in one run on this
# machine, then the running node (bench_node.py) and its ExecuteInstruction action (bench_action.py). JSON in .cache/bench/. PLAY=DIR scores annotate's proposals on
# the completion detector's held-out recordings in that play folder (default: the bundled play).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
mkdir -p .cache/bench
# LeRobot's DiffusionPolicy in its own environment (lerobot 0.4.4 pins torch < 2.11), made once.
bash launch_scripts/lerobot_env.sh
LEROBOT_PY=.cache/lerobot-venv/bin/python
for preset in cpu kitchen paper; do
  iters=15; [ "$preset" = paper ] && iters=3
  ./target/release/playfusion bench --model "config/model/$preset.yaml" --train-iters "$iters" --sample-iters "$iters" --json > ".cache/bench/policy_$preset.json"
done
# Side by side with LeRobot at its small U-Net, alternating the two, at 2 threads and at 1.
for threads in 2 1; do
  for round in 1 2 3; do
    ./target/release/playfusion bench --model config/model/lerobot_small.yaml --threads "$threads" --train-iters 1 --batch 8 --sample-iters 15 --json > ".cache/bench/lerobot_small_t${threads}_r${round}.json"
    "$LEROBOT_PY" tests/harness/lerobot_bench.py --threads "$threads" --iters 15 2>/dev/null > ".cache/bench/lerobot_t${threads}_r${round}.json"
  done
done
./target/release/playfusion bench-language --json > .cache/bench/language.json
./target/release/playfusion bench-workspace --json > .cache/bench/workspace.json
python tests/harness/reference_bench.py --model config/model/cpu.yaml > .cache/bench/reference_pytorch.json
python tests/harness/bench_train.py > .cache/bench/train.txt
python tests/harness/bench_lerobot.py > .cache/bench/lerobot_import.md
python tests/harness/bench_annotate.py > .cache/bench/annotate.md
python tests/harness/score_proposals.py --play "${PLAY:-tests/data/kitchen_play}" > .cache/bench/proposals.md
python tests/harness/bench_distributed.py > .cache/bench/distributed.md
python tests/harness/bench_node.py 2>/dev/null | grep -E '^(\||reference)' > .cache/bench/node_table.md
python tests/harness/bench_action.py > .cache/bench/action.md
cargo bench --locked --bench dds_security 2>/dev/null > .cache/bench/dds_security.md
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
print()
print("| preset | chunk, DDIM | of which: g (vision etc.) | plain U-Net pass | optimised / plain | on a camera stream | DDPM chunk | 4 draws in one batch |")
print("|---|---|---|---|---|---|---|---|")
for p in ["cpu", "kitchen", "paper"]:
    b = json.load(open(f".cache/bench/policy_{p}.json"))
    print(f"| {p} | {b['ddim_fast_interleaved_ms_median']:.1f} ms | {b['condition_ms_median']:.1f} ms | {b['ddim_plain_pass_ms_median']:.1f} ms | "
          f"{b['fast_sampling_speedup']:.2f}x faster | {b['ddim_streaming_chunk_ms_median']:.1f} ms | {b['ddpm_chunk_ms_median']:.1f} ms ({b['ddpm_steps']} steps) | {b['ddim_batch4_ms_median']:.1f} ms |")
print()
print("| threads | playfusion, lerobot_small (DDIM 10) | of which: g | on a camera stream | LeRobot 0.4.4 DiffusionPolicy | ratio | ratio on a stream |")
print("|---|---|---|---|---|---|---|")
for t in [2, 1]:
    ours = [json.load(open(f".cache/bench/lerobot_small_t{t}_r{i}.json")) for i in (1, 2, 3)]
    theirs = [json.load(open(f".cache/bench/lerobot_t{t}_r{i}.json")) for i in (1, 2, 3)]
    o = sorted(x["ddim_fast_interleaved_ms_median"] for x in ours)[1]
    g = sorted(x["condition_ms_median"] for x in ours)[1]
    st = sorted(x["ddim_streaming_chunk_ms_median"] for x in ours)[1]
    l = sorted(x["ddim10_chunk_ms_median"] for x in theirs)[1]
    print(f"| {t} | {o:.1f} ms | {g:.1f} ms | {st:.1f} ms | {l:.1f} ms (torch {theirs[0]['torch']}) | {l / o:.2f}x | {l / st:.2f}x |")
print()
print("| preset, threads | DDIM 10 | consistency 1 step | 2 steps | 3 steps | 2 steps on a camera stream | 2 steps against DDIM 10 | LeRobot 0.4.4 DDIM 10 | 2 steps against LeRobot | on a stream against LeRobot |")
print("|---|---|---|---|---|---|---|---|---|---|")
rows = [(f"kitchen, {r['policy_cpu']['threads']}", [json.load(open(".cache/bench/policy_kitchen.json"))], None)]
rows += [(f"lerobot_small, {t}", [json.load(open(f".cache/bench/lerobot_small_t{t}_r{i}.json")) for i in (1, 2, 3)],
          [json.load(open(f".cache/bench/lerobot_t{t}_r{i}.json")) for i in (1, 2, 3)]) for t in (2, 1)]
for name, ours, theirs in rows:
    mid = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    ddim = mid([x["consistency"]["ddim_chunk_ms_median"] for x in ours])
    few = {n: mid([dict(map(tuple, x["consistency"]["consistency_chunk_ms_median"]))[n] for x in ours]) for n in (1, 2, 3)}
    stream = mid([dict(map(tuple, x["consistency"]["streaming_chunk_ms_median"]))[2] for x in ours])
    lr = mid([x["ddim10_chunk_ms_median"] for x in theirs]) if theirs else None
    print(f"| {name} | {ddim:.1f} ms | {few[1]:.1f} ms | {few[2]:.1f} ms | {few[3]:.1f} ms | {stream:.1f} ms | {ddim / few[2]:.2f}x | "
          f"{f'{lr:.1f} ms' if lr else ''} | {f'{lr / few[2]:.1f}x' if lr else ''} | {f'{lr / stream:.1f}x' if lr else ''} |")
print()
for name, ours, _ in rows:
    c = [x["consistency"] for x in ours]
    widest = ", ".join(f"{x['avx2_against_widest_ms_median'][2]:.2f}x" for x in c)
    groups = ", ".join(f"{x['one_panel_against_groups_ms_median'][2]:.2f}x" for x in c)
    half = ", ".join(f"{x['half_panels']['speedup']:.2f}x" for x in c)
    moved = max(x["half_panels"]["max_action_difference"] for x in c)
    print(f"{name}, 2 steps on a stream: AVX-512 block against AVX2 {widest}; groups of panels against one {groups}; half-precision panels (vision and U-Net) against float32 {half} (actions moved by at most {moved:.1e})")
l, rl = r["language"], ref["language"]
print(f"| MiniLM: one instruction | {l['single_ms_median']:.2f} ms | {rl['single_ms_median']:.2f} ms | {rl['single_ms_median'] / l['single_ms_median']:.2f}x |")
print(f"| MiniLM: batch of 64 | {l['batch_ms_median']:.1f} ms ({l['batch_sentences_per_s']:.0f}/s) | {rl['batch64_ms_median']:.1f} ms ({rl['batch64_sentences_per_s']:.0f}/s) | {rl['batch64_ms_median'] / l['batch_ms_median']:.2f}x |")
PY
grep '^|' .cache/bench/train.txt
cat .cache/bench/lerobot_import.md
cat .cache/bench/annotate.md
cat .cache/bench/node_table.md
