"""Writes tests/golden/diffusers_schedulers.json: reference numbers from Python `diffusers`
(DDPMScheduler, DDIMScheduler) that tests/diffusion_golden.rs compares the Rust scheduler against.

Run: .venv/bin/python tests/golden/make_diffusers_golden.py
"""

import json
import pathlib

import diffusers
import torch
from diffusers import DDIMScheduler, DDPMScheduler

OUT = pathlib.Path(__file__).with_name("diffusers_schedulers.json")
SAMPLE = torch.tensor([[0.9, -0.4, 0.05, -1.3], [0.2, 0.7, -0.8, 1.1]], dtype=torch.float32)
EPS = torch.tensor([[0.3, -1.2, 0.6, 0.1], [-0.5, 0.4, 1.5, -0.9]], dtype=torch.float32)


def case(schedule: str, n: int, ks: list[int]) -> dict:
    common = dict(
        num_train_timesteps=n,
        beta_schedule=schedule,
        beta_start=1e-4,
        beta_end=0.02,
        clip_sample=True,
        clip_sample_range=1.0,
        prediction_type="epsilon",
    )
    ddpm = DDPMScheduler(variance_type="fixed_small", **common)
    ddpm.set_timesteps(n)
    ddpm_steps = []
    for t in [int(x) for x in ddpm.timesteps[:: max(1, n // 5)]] + [0]:
        # diffusers draws the variance noise itself from the generator: replay the same draw here.
        seed = n * 1000 + t
        noise = torch.randn(SAMPLE.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float32)
        prev = ddpm.step(EPS, t, SAMPLE, generator=torch.Generator().manual_seed(seed)).prev_sample
        ddpm_steps.append({"t": t, "noise": noise.flatten().tolist(), "prev_sample": prev.flatten().tolist()})
    out = {
        "schedule": schedule,
        "train_steps": n,
        "betas": ddpm.betas.tolist(),
        "alphas_cumprod": ddpm.alphas_cumprod.tolist(),
        "ddpm_timesteps": [int(t) for t in ddpm.timesteps],
        "ddpm_variance": [float(ddpm._get_variance(t)) for t in range(n)],
        "ddpm_steps": ddpm_steps,
        "ddim": [],
    }
    for k in ks:
        ddim = DDIMScheduler(set_alpha_to_one=True, steps_offset=0, **common)
        ddim.set_timesteps(k)
        steps = []
        for t in ddim.timesteps:
            prev = ddim.step(EPS, int(t), SAMPLE, eta=0.0).prev_sample
            steps.append({"t": int(t), "prev_sample": prev.flatten().tolist()})
        out["ddim"].append({"inference_steps": k, "timesteps": [int(t) for t in ddim.timesteps], "steps": steps})
    return out


def main() -> None:
    cases = []
    for schedule in ["squaredcos_cap_v2", "linear"]:
        for n, ks in [(10, [1, 5, 10]), (25, [5, 10]), (50, [10, 16, 50]), (100, [10, 16]), (1000, [10, 100])]:
            cases.append(case(schedule, n, ks))
    meta = {
        "diffusers": diffusers.__version__,
        "torch": torch.__version__,
        "sample": SAMPLE.flatten().tolist(),
        "eps": EPS.flatten().tolist(),
        "shape": list(SAMPLE.shape),
    }
    OUT.write_text(json.dumps({"meta": meta, "cases": cases}))
    print(f"wrote {OUT} ({len(cases)} cases, diffusers {diffusers.__version__})")


if __name__ == "__main__":
    main()
